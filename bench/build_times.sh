#!/usr/bin/env bash
# How long lieba takes to build, as a user and a maintainer meet it:
#
#   bench/build_times.sh [clean] [touch] [python] [ci]     (default: all four)
#
#   clean   a release build of lieba-cli, dependencies included, into an
#           empty target directory (`cargo build --release -p lieba-cli`)
#   touch   after it, one file of the core touched (crates/lieba/src/schur.rs)
#           and the CLI rebuilt: what every change to the solver costs
#   python  `pip install ./crates/lieba-py` into a fresh venv, from source,
#           with an empty target directory (what a Python user does; pip
#           fetches maturin into its build environment)
#   ci      `.ci/run` on a clean clone of this repository's HEAD
#
# Each step prints its wall-clock seconds; the crates' sources are taken
# from cargo's cache (~/.cargo/registry), as on any machine that has
# fetched them once. Scratch directories are under ${TMPDIR:-/tmp} and
# removed afterwards. BENCHMARKS.md ("Build times") gives the figures.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
STEPS=("$@")
if [ ${#STEPS[@]} -eq 0 ]; then STEPS=(clean touch python ci); fi
SCRATCH=$(mktemp -d "${TMPDIR:-/tmp}/lieba-build-times.XXXXXX")
trap 'rm -rf "$SCRATCH"' EXIT
echo "bench/build_times.sh: $(nproc) cores, $(cargo --version), commit $(git rev-parse --short HEAD)"

seconds() { # LABEL COMMAND...: runs COMMAND, prints LABEL and its seconds
  local label=$1
  shift
  local t0 t1
  t0=$(date +%s.%N)
  "$@" >"$SCRATCH/$label.log" 2>&1 || {
    echo "$label: failed (log: $SCRATCH/$label.log)" >&2
    tail -20 "$SCRATCH/$label.log" >&2
    exit 1
  }
  t1=$(date +%s.%N)
  awk -v l="$label" -v a="$t0" -v b="$t1" -v c="$*" 'BEGIN { printf "%-8s %7.1f s  %s\n", l, b - a, c }'
}

for step in "${STEPS[@]}"; do
  case $step in
    clean)
      seconds clean env CARGO_TARGET_DIR="$SCRATCH/target" cargo build --release -p lieba-cli
      ;;
    touch)
      [ -x "$SCRATCH/target/release/lieba" ] ||
        seconds clean env CARGO_TARGET_DIR="$SCRATCH/target" cargo build --release -p lieba-cli
      touch crates/lieba/src/schur.rs
      seconds touch env CARGO_TARGET_DIR="$SCRATCH/target" cargo build --release -p lieba-cli
      ;;
    python)
      python3 -m venv "$SCRATCH/venv"
      seconds python env CARGO_TARGET_DIR="$SCRATCH/target-py" \
        "$SCRATCH/venv/bin/pip" install --quiet --disable-pip-version-check ./crates/lieba-py
      "$SCRATCH/venv/bin/python" -c "import lieba; print('python   imports lieba', lieba.__file__)"
      ;;
    ci)
      git clone -q "$ROOT" "$SCRATCH/clone"
      seconds ci "$SCRATCH/clone/.ci/run"
      grep -E "^test result|passed|SKIPPED" "$SCRATCH/ci.log" | tail -5
      ;;
    *)
      echo "bench/build_times.sh: unknown step $step (clean, touch, python, ci)" >&2
      exit 2
      ;;
  esac
done
