#!/usr/bin/env python3
"""Two lieba binaries alternated on the COLMAP models bench/colmap.py kept.

    python3 bench/colmap.py --threads 2 --models SIMPLE_RADIAL,OPENCV \\
        --large-models SIMPLE_RADIAL,OPENCV --keep DIR        # the models, and COLMAP's figures
    python3 bench/colmap_before_after.py DIR ROUNDS before=PATH after=PATH

Each round runs every kept model (DIR/<case>/model) with both binaries, the
order alternating between rounds, with the `lieba solve` flags bench/colmap.py
uses (2 threads, --max-iterations 100, --function-tolerance 1e-10, COLMAP's
refine options, gauge two-cams-from-world). It prints per case the median
seconds.total of each binary, the median over rounds of after/before with
its range, and whether the iterations and the final ½Σr² are the same bits;
then the geometric mean of the per-case medians.
"""
import json
import math
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path


def main():
    if len(sys.argv) != 5:
        sys.exit(__doc__)
    keep, rounds = Path(sys.argv[1]), int(sys.argv[2])
    bins = dict(b.split("=", 1) for b in sys.argv[3:])
    labels = list(bins)
    cases = sorted(p for p in keep.iterdir() if (p / "model").is_dir())
    if not cases:
        sys.exit(f"{keep}: no kept models (DIR/<case>/model)")
    seconds = {c.name: {k: [] for k in labels} for c in cases}
    result = {c.name: {} for c in cases}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(rounds):
            order = labels if r % 2 == 0 else labels[::-1]
            for c in cases:
                for k in order:
                    j = Path(tmp) / f"{k}.json"
                    cmd = [bins[k], "solve", str(c / "model"), "--output", str(Path(tmp) / f"out-{k}"),
                           "--json", str(j), "--threads", "2", "--quiet", "--max-iterations", "100",
                           "--function-tolerance", "1e-10",
                           "--refine", "focal,extra,poses,sensor-from-rig,points",
                           "--gauge", "two-cams-from-world"]
                    p = subprocess.run(cmd, capture_output=True, text=True)
                    if p.returncode not in (0, 3):
                        sys.exit(f"{c.name} {k}: exit {p.returncode}: {p.stderr[-300:]}")
                    d = json.loads(j.read_text())
                    seconds[c.name][k].append(d["seconds"]["total"])
                    result[c.name][k] = (d["iterations"], d["final_cost_px2"])
    a, b = labels
    print(f"{'case':32s} {a:>9s} s {b:>9s} s  {b}/{a} [range]   iterations, final cost")
    medians = []
    for c in seconds:
        ratios = [y / x for x, y in zip(seconds[c][a], seconds[c][b])]
        m = statistics.median(ratios)
        medians.append(m)
        same = "the same bits" if result[c][a] == result[c][b] else f"DIFFERENT: {result[c][b]}"
        print(f"{c:32s} {statistics.median(seconds[c][a]):11.4f} {statistics.median(seconds[c][b]):11.4f}"
              f"  {m:.3f} [{min(ratios):.2f}-{max(ratios):.2f}]   {result[c][a][0]}, {same}")
    geo = math.exp(sum(map(math.log, medians)) / len(medians))
    print(f"geometric mean of {b}/{a} over {len(medians)} cases: {geo:.3f} ({rounds} rounds, 2 threads)")


if __name__ == "__main__":
    main()
