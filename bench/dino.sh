#!/usr/bin/env bash
# The dinosaur benchmark: lieba (paper and default strategies) against SciPy's
# least_squares on the same problem, in one invocation, same thread count.
#   bench/dino.sh [THREADS] [REPEAT] [colmap]
# With "colmap" it then also runs bench/colmap_dino.py (lieba against
# COLMAP's bundle adjuster; needs .venv from scripts/test, with pycolmap).
# Installs the peer's pinned requirements (bench/requirements.txt) into
# bench/.venv on first use. Reading and initial values are not timed.
set -euo pipefail
cd "$(dirname "$0")/.."
threads=${1:-2}
repeat=${2:-5}
colmap=${3:-}
if [ ! -x bench/.venv/bin/python ]; then
  python3 -m venv bench/.venv
  bench/.venv/bin/pip install --quiet -r bench/requirements.txt
fi
cargo build --release --quiet -p lieba-cli
out=$(mktemp -d)
echo "machine: $(nproc) cores, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ //'), threads $threads"
./target/release/lieba bench --threads "$threads" --repeat "$repeat" --json "$out/lieba.json"
echo
bench/.venv/bin/python bench/scipy_dino.py --threads "$threads" --json "$out/scipy.json" > "$out/scipy.txt"
grep -E "^(numpy|==| +(final e|solve seconds|nfev))" "$out/scipy.txt" || true
echo
python3 - "$out/lieba.json" "$out/scipy.json" <<'PY'
import json, sys
lieba = json.load(open(sys.argv[1]))
scipy = json.load(open(sys.argv[2]))
print(f"{'solver':<28} {'final e px':>11} {'seconds':>9} {'scipy/lieba':>12}")
rows = [(f"lieba {r['strategy']}", r["final_e_px"], r["median_seconds"]["total"]) for r in lieba]
rows += [(f"scipy {c['name']}", c["final_e_px"], c["seconds"]) for c in scipy["configs"]]
for name, e, s in rows:
    print(f"{name:<28} {e:>11.6f} {s:>9.3f}")
print()
print("time for lieba to reach the peer's final e (from its per-iteration history), and the ratio:")
for r in lieba:
    for c in scipy["configs"]:
        reach = next((s for e, s in r["history"] if e is not None and e <= c["final_e_px"]), None)
        if reach is None:
            print(f"  lieba {r['strategy']:<8} never reaches scipy {c['name']} e {c['final_e_px']:.6f}")
            continue
        print(f"  lieba {r['strategy']:<8} reaches scipy {c['name']:<9} e {c['final_e_px']:.6f} px after {reach:.4f} s: "
              f"{reach / c['seconds']:.5f} of scipy's {c['seconds']:.3f} s ({c['seconds'] / reach:.0f}x faster)")
PY
rm -rf "$out"
if [ "$colmap" = colmap ]; then
  echo
  .venv/bin/python bench/colmap_dino.py --threads "$threads" --lieba ./target/release/lieba
fi
