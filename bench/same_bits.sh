#!/usr/bin/env bash
# Whether two lieba binaries give the same solves, bit for bit: each solves
# the real problems below (2 threads) and the final cost, the iteration
# count and every output file are compared.
#
#   BAL=path/to/bal bench/same_bits.sh BEFORE AFTER
#
# BAL: the official files as ladybug/problem-49-7776-pre.txt and
# dubrovnik/problem-16-22106-pre.txt (BENCHMARKS.md, "Data"); without it
# the BAL cases are skipped, and said so. The other cases are in data/.
set -euo pipefail
cd "$(dirname "$0")/.."
A=$(realpath "$1"); B=$(realpath "$2")
T=$(mktemp -d "${TMPDIR:-/tmp}/lieba-same-bits.XXXXXX")
trap 'rm -rf "$T"' EXIT
cases() {
  if [ -n "${BAL:-}" ]; then
    echo "ladybug $BAL/ladybug/problem-49-7776-pre.txt"
    echo "ladybug-iterative $BAL/ladybug/problem-49-7776-pre.txt --linear-solver iterative"
    echo "dubrovnik $BAL/dubrovnik/problem-16-22106-pre.txt"
    echo "dubrovnik-exact $BAL/dubrovnik/problem-16-22106-pre.txt --exact-hessian"
  else
    echo "bench/same_bits.sh: SKIPPED: the BAL cases (BAL is not set)" >&2
  fi
  echo "sfm-92 data/colmap-real/sfm-92"
  echo "sfm-92-huber data/colmap-real/sfm-92 --loss huber:1"
  echo "video-7 data/colmap-real/video-7"
  echo "maupertuis data/colmap-maupertuis"
  echo "kermit data/bundler-kermit/bundle.out"
  echo "dinosaur-paper --strategy paper --gauge-axis y"
}
differ=0
while read -r name args; do
  for l in a b; do
    bin=$A; [ $l = b ] && bin=$B
    # shellcheck disable=SC2086
    "$bin" solve $args --threads 2 --quiet --output "$T/$name-$l" --json "$T/$name-$l.json" \
      >/dev/null 2>"$T/$name-$l.err" || echo "$?" >"$T/$name-$l.rc"
  done
  if python3 - "$T" "$name" <<'PY'
import filecmp, json, os, sys
T, n = sys.argv[1:]
a, b = (json.load(open(f"{T}/{n}-{l}.json")) for l in "ab")
same = (a["final_cost_px2"], a["iterations"]) == (b["final_cost_px2"], b["iterations"])
da, db = f"{T}/{n}-a", f"{T}/{n}-b"
files = sorted(os.listdir(da)) if os.path.isdir(da) else []
same = same and all(filecmp.cmp(f"{da}/{f}", f"{db}/{f}", shallow=False) for f in files)
print(f"{n:18s} {'same' if same else 'DIFFERENT'}: final ½Σr² {a['final_cost_px2']!r} / "
      f"{b['final_cost_px2']!r}, iterations {a['iterations']} / {b['iterations']}, "
      f"{len(files)} output files; seconds {a['seconds']['total']:.3f} / {b['seconds']['total']:.3f}")
sys.exit(0 if same else 1)
PY
  then :; else differ=1; fi
done < <(cases)
exit $differ
