#!/usr/bin/env python3
"""lieba against COLMAP's bundle adjuster (pycolmap 4.2.1) on real COLMAP models.

Runs both adjusters on every COLMAP model (a folder with cameras, images
and points3D, .bin or .txt) under each folder it is given, and prints one
table: residuals (one per keypoint with a 3-D point), input RMS, each
adjuster's final RMS, iterations and seconds, and lieba's time to reach
COLMAP's final cost x (1 + 1e-6) with its ratio to COLMAP's time.

    python3 bench/colmap_real.py [--threads 2] [--lieba PATH] [--repeat 1]
        [--function-tolerance 1e-10] [--max-iterations 100] [--json out.json] FOLDER...

Both sides are bench/colmap.py's (same environment bench/.venv-colmap,
same options): COLMAP is pycolmap.create_default_bundle_adjuster(options,
config, rec).solve() with its default refine options, every registered
image in the config, the gauge TWO_CAMS_FROM_WORLD (what
pycolmap.bundle_adjustment does), solver_options.num_threads = --threads
and min_num_residuals_for_cpu_multi_threading = 0; lieba is `lieba solve
MODEL --output OUT --json J --threads N --quiet --gauge two-cams-from-world
...`. RMS = sqrt(Σ‖r‖²/n) over every keypoint that has a 3-D point,
computed here with pycolmap from the model each adjuster wrote (COLMAP's in
memory, lieba's read back from OUT). The script fails when lieba's initial
½Σr² differs from Ceres' initial_cost by more than 1e-9 relative or its
residual count from Ceres' num_residual_blocks. With --repeat N each side
runs N times and the table gives the median seconds.

The repository bundles the two real models of BENCHMARKS.md under
data/colmap-real/ (their README gives source and counts):

    python3 bench/colmap_real.py --threads 2 data/colmap-real
"""
import argparse
import json
import math
import statistics
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import colmap as bench  # noqa: E402  (bench/colmap.py: environment, both runners)


def models_under(folders):
    found = []
    for f in folders:
        f = Path(f)
        for d in sorted([f] + [p for p in f.rglob("*") if p.is_dir()]):
            names = {p.name for p in d.iterdir() if p.is_file()}
            if {"cameras.bin", "images.bin", "points3D.bin"} <= names or \
               {"cameras.txt", "images.txt", "points3D.txt"} <= names:
                found.append(d)
    return found


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("folders", nargs="+", type=Path)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--lieba", type=Path, default=None)
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--function-tolerance", type=float, default=1e-10)
    ap.add_argument("--max-iterations", type=int, default=100)
    ap.add_argument("--timeout", type=float, default=900)
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args()
    if not bench.in_venv():
        bench.ensure_venv()
        import os
        os.execv(str(bench.VENV / "bin" / "python"), [str(bench.VENV / "bin" / "python"), __file__] + sys.argv[1:])
    lieba = a.lieba or bench.LIEBA
    if not lieba.exists():
        sys.exit(f"{lieba} does not exist: cargo build --release -p lieba-cli, or --lieba PATH")
    a.lieba_path = str(lieba)
    a.lieba_plain = False
    a.refine = bench.DEFAULT_REFINE.split(",")
    a.gauge = "two-cams-from-world"
    a.gradient_tolerance = 0.0
    a.parameter_tolerance = 0.0
    import numpy as np
    import pycolmap
    consts = {"images": [], "cameras": [], "points": []}
    models = models_under(a.folders)
    if not models:
        sys.exit(f"no COLMAP model under {', '.join(map(str, a.folders))}")
    print(f"pycolmap {pycolmap.__version__} (Ceres {pycolmap.__ceres_version__}); lieba {lieba}; "
          f"threads {a.threads} each; function tolerance {a.function_tolerance:g}; "
          f"median of {a.repeat} run{'s' if a.repeat > 1 else ''}")
    head = ("model", "residuals", "input RMS", "COLMAP RMS", "lieba RMS", "COLMAP ½Σr²", "lieba ½Σr²",
            "COLMAP it", "lieba it", "COLMAP s", "lieba s", "lieba to COLMAP's cost s", "ratio")
    rows, failures, figures = [], [], []
    for m in models:
        try:
            cs, ls = [], []
            for _ in range(a.repeat):
                c = bench.run_colmap(pycolmap, np, m, a, consts)
                with tempfile.TemporaryDirectory() as work:
                    l = bench.run_lieba(pycolmap, np, m, Path(work), a, c["final_cost"], consts)
                cs.append(c)
                ls.append(l)
            c, l = cs[-1], ls[-1]
            if not math.isclose(l["initial_cost"], c["initial_cost"], rel_tol=1e-9):
                raise bench.Failed(f"lieba's initial ½Σr² {l['initial_cost']:.12e} is not Ceres' "
                                   f"initial_cost {c['initial_cost']:.12e}")
            if l["observations"] != c["observations"]:
                raise bench.Failed(f"lieba has {l['observations']} residuals, COLMAP {c['observations']}")
            c_s = statistics.median(x["seconds"] for x in cs)
            l_s = statistics.median(x["seconds"] for x in ls)
            reaches = [x["reach"] for x in ls]
            reach = None if any(r is None for r in reaches) else statistics.median(reaches)
            rows.append((str(m), str(c["observations"]), f"{c['initial_rms']:.6f}", f"{c['rms']:.7f}",
                         f"{l['rms']:.7f}", f"{c['own_final_cost']:.4f}", f"{l['own_final_cost']:.4f}",
                         str(c["iterations"]), str(l["iterations"]), f"{c_s:.3f}",
                         f"{l_s:.3f}", bench.fmt(reach, ".3f", "not reached"),
                         bench.fmt(None if reach is None else reach / c_s, ".3f", "-")))
            figures.append(dict(model=str(m), colmap=cs, lieba=ls, colmap_seconds=c_s, lieba_seconds=l_s,
                                reach_seconds=reach))
            if l["rms"] > c["rms"] * (1 + 1e-6):
                failures.append(f"{m}: lieba's RMS {l['rms']:.9f} is above COLMAP's {c['rms']:.9f} x (1 + 1e-6)")
            failures += [f"{m}: {n}" for n in l["notes"]]
        except bench.Failed as e:
            failures.append(f"{m}: {e}")
    widths = [max(len(h), *(len(r[i]) for r in rows)) if rows else len(h) for i, h in enumerate(head)]
    print("  ".join(h.rjust(w) for h, w in zip(head, widths)))
    for r in rows:
        print("  ".join(v.rjust(w) for v, w in zip(r, widths)))
    for f in failures:
        print("FAILED: " + f)
    if a.json:
        a.json.write_text(json.dumps(figures, indent=1, default=str))
    sys.exit(1 if failures else 0)


if __name__ == "__main__":
    main()
