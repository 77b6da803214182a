#!/usr/bin/env python3
"""The large synthetic BAL problem: lieba (iterative and sparse reduced
camera system) against Ceres (ITERATIVE_SCHUR with SCHUR_JACOBI, and
SPARSE_SCHUR), one after the other, same threads, same iteration bound.

    python3 bench/large.py [--threads 2] [--max-iterations 10]
        [--cameras 1000 --points 200000 --views 6 --seed 1]
        [--lieba PATH] [--ceres PATH] [--solvers LIST] [--json out.json]

Generates the seeded problem with `lieba synthetic` (into a temporary
directory, or --problem PATH to keep/reuse it), builds lieba with cargo
(unless --lieba) and the Ceres driver with bench/ceres/run.sh's cmake setup
(unless --ceres; installs nothing: run bench/ceres/run.sh once if
libceres-dev is missing), then runs each solver under /usr/bin/time -v:

  lieba solve FILE --linear-solver iterative|sparse --threads T
        --max-iterations N --quiet --json J
        (lieba-chain: --linear-solver iterative --preconditioner chain)
  bench/ceres/build/bal_ceres FILE --linear-solver iterative_schur|sparse_schur
        --threads T --max-iterations N --drop-behind-camera
        --function-tolerance 1e-10

Ceres gets lieba's default function tolerance (1e-10) so that neither stops
early on its own rule: both run N iterations.  lieba's --max-iterations
counts accepted steps, Ceres' counts all iterations; the table shows both
("iter" accepted, "trials" all linear solves).  --drop-behind-camera makes
Ceres solve the observations lieba's reader keeps (the synthetic problem has
none behind a camera; the script checks that the initial costs agree).

Printed per solver: threads, accepted iterations and trials, initial and
final ½Σr² (px²), the median seconds per iteration (over the differences of
the cumulative times each solver prints per iteration: lieba's JSON history,
Ceres' ITER lines; the initial evaluation, iteration 0, is left out), the
solve's total seconds (lieba seconds.total, Ceres total_time_in_seconds:
reading the file excluded), the wall time of the whole process, and peak
RSS; "to common" is the solve time at which each solver first reached
the highest of the final costs (so every solver reaches it: lieba's
accepted history entries, Ceres' ITER lines), and "load" the 1-minute load
average when the run started (this machine is shared).  When lieba's history has linear_iterations (CG steps per trial), the
PCG iterations per LM step are printed too.
"""
import argparse
import json
import re
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SOLVERS = ("lieba-iterative", "lieba-chain", "lieba-sparse", "ceres-iterative_schur", "ceres-sparse_schur")


def time_v(stderr, key):
    m = re.search(re.escape(key) + r": (.+)", stderr)
    return m.group(1).strip() if m else None


def wall_seconds(stderr):
    s = time_v(stderr, "Elapsed (wall clock) time (h:mm:ss or m:ss)")
    if s is None:
        return float("nan")
    parts = [float(x) for x in s.split(":")]
    return sum(p * 60 ** i for i, p in enumerate(reversed(parts)))


def rss_mb(stderr):
    s = time_v(stderr, "Maximum resident set size (kbytes)")
    return int(s) / 1024 if s else float("nan")


def diffs(times):
    return [b - a for a, b in zip(times, times[1:])]


def run_lieba(binary, path, solver, a):
    extra = []
    if solver == "chain":
        solver, extra = "iterative", ["--preconditioner", "chain"]
    with tempfile.TemporaryDirectory() as d:
        j = Path(d) / "s.json"
        p = subprocess.run(["/usr/bin/time", "-v", str(binary), "solve", str(path), "--linear-solver", solver,
                            *extra, "--threads", str(a.threads), "--max-iterations", str(a.max_iterations),
                            "--quiet", "--json", str(j)], capture_output=True, text=True)
        if p.returncode != 0:
            sys.exit(f"lieba {solver} failed:\n{p.stderr}")
        s = json.loads(j.read_text())
    h = s["history"]
    row = dict(history=[(t["cost_px2"], t["seconds"]) for t in h if t["accepted"]],
               solver=f"lieba {s['linear_solver']}" + (" chain" if extra else ""), threads=s["threads"], iterations=s["iterations"],
               trials=s["linear_solves"], initial=s["initial_cost_px2"], final=s["final_cost_px2"],
               per_iteration=statistics.median(diffs([t["seconds"] for t in h])),
               seconds=s["seconds"]["total"], wall=wall_seconds(p.stderr), rss=rss_mb(p.stderr),
               termination=s["termination"]["reason"],
               phases={k: v for k, v in s["seconds"].items() if k != "total"})
    if h and "linear_iterations" in h[-1]:
        row["linear_iterations"] = [t["linear_iterations"] for t in h[1:]]
    return row


def run_ceres(binary, path, solver, a):
    p = subprocess.run(["/usr/bin/time", "-v", str(binary), str(path), "--linear-solver", solver,
                        "--threads", str(a.threads), "--max-iterations", str(a.max_iterations),
                        "--drop-behind-camera", "--function-tolerance", "1e-10"],
                       capture_output=True, text=True)
    m = re.search(r"^RESULT .*", p.stdout, re.M)
    if m is None:
        sys.exit(f"Ceres {solver} failed:\n{p.stdout[-3000:]}\n{p.stderr[-3000:]}")
    f = dict(kv.split("=", 1) for kv in m.group(0).split()[1:])
    iters = [(float(c), float(t)) for c, t in re.findall(r"^ITER \d+ cost=(\S+) cumulative_time=(\S+)", p.stdout, re.M)]
    times = [t for _, t in iters]
    dropped = re.search(r"^DROPPED (\d+)", p.stdout, re.M)
    lin = re.search(r"Linear solver\s+(\d+\.\d+)", p.stdout)
    return dict(history=iters, solver=f"Ceres {solver.upper()}", threads=a.threads, iterations=int(f["successful"]) - 1,
                trials=int(f["iterations"]), initial=float(f["initial_cost"]), final=float(f["final_cost"]),
                per_iteration=statistics.median(diffs(times)), seconds=float(f["total_seconds"]),
                wall=wall_seconds(p.stderr), rss=rss_mb(p.stderr), termination=f["termination"],
                dropped=int(dropped.group(1)) if dropped else 0,
                linear_solver_seconds=float(lin.group(1)) if lin else None)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--max-iterations", type=int, default=10)
    ap.add_argument("--cameras", type=int, default=1000)
    ap.add_argument("--points", type=int, default=200000)
    ap.add_argument("--views", type=int, default=6)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--problem", type=Path, default=None,
                    help="BAL file to write (and reuse if it exists); default: a temporary file")
    ap.add_argument("--lieba", type=Path, default=None, help="lieba binary (default: cargo build)")
    ap.add_argument("--ceres", type=Path, default=None, help="bal_ceres binary (default: cmake build)")
    ap.add_argument("--solvers", default=",".join(SOLVERS), help=f"comma-separated subset of {','.join(SOLVERS)}")
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args()
    solvers = a.solvers.split(",")
    for s in solvers:
        if s not in SOLVERS:
            sys.exit(f"unknown solver {s}; expected one of {', '.join(SOLVERS)}")

    lieba = a.lieba
    if lieba is None:
        subprocess.run(["cargo", "build", "--release", "--quiet", "-p", "lieba-cli"], cwd=ROOT, check=True)
        lieba = ROOT / "target" / "release" / "lieba"
    ceres = a.ceres
    if ceres is None and any(s.startswith("ceres") for s in solvers):
        build = ROOT / "bench" / "ceres" / "build"
        subprocess.run(["cmake", "-S", str(build.parent), "-B", str(build), "-DCMAKE_BUILD_TYPE=Release"],
                       check=True, capture_output=True)
        subprocess.run(["cmake", "--build", str(build), "-j"], check=True, capture_output=True)
        ceres = build / "bal_ceres"

    tmp = tempfile.TemporaryDirectory()
    path = a.problem or Path(tmp.name) / f"synthetic-{a.cameras}-{a.points}-{a.views}-seed{a.seed}.bal"
    if not path.exists():
        p = subprocess.run(["/usr/bin/time", "-v", str(lieba), "synthetic", "--cameras", str(a.cameras),
                            "--points", str(a.points), "--views", str(a.views), "--seed", str(a.seed), str(path)],
                           capture_output=True, text=True, check=True)
        print(f"{p.stdout.strip()} ({wall_seconds(p.stderr):.1f} s, {rss_mb(p.stderr):.0f} MB)")
    else:
        print(f"reusing {path}")
    print(f"threads {a.threads}, at most {a.max_iterations} iterations each; cost = ½Σr² (px²); "
          "s/iter = median over iterations; seconds = solve only; wall = whole process", flush=True)

    rows = []
    for s in solvers:
        kind, solver = s.split("-", 1)
        load = Path("/proc/loadavg").read_text().split()[0]
        r = run_lieba(lieba, path, solver, a) if kind == "lieba" else run_ceres(ceres, path, solver, a)
        r["load"] = float(load)
        rows.append(r)
        print(f"  done: {r['solver']} ({r['wall']:.1f} s)", file=sys.stderr, flush=True)

    init = rows[0]["initial"]
    for r in rows:
        if abs(r["initial"] - init) > 1e-9 * init:
            print(f"WARNING: {r['solver']} starts from ½Σr² = {r['initial']:.10e}, not {init:.10e}")
        if r.get("dropped"):
            print(f"WARNING: Ceres dropped {r['dropped']} observations behind their camera")

    # a cost every solver reaches: the highest final cost
    common = max(r["final"] for r in rows)
    for r in rows:
        r["to_common"] = next((t for c, t in r["history"] if c <= common), float("nan"))
    print()
    print(f"common cost (the highest final ½Σr², reached by every solver): {common:.7e}")
    print(f"{'solver':<22} {'thr':>3} {'iter':>4} {'trials':>6} {'initial':>14} {'final':>14} "
          f"{'s/iter':>7} {'seconds':>8} {'to common':>9} {'wall':>7} {'RSS MB':>7} {'load':>5}")
    for r in rows:
        print(f"{r['solver']:<22} {r['threads']:>3} {r['iterations']:>4} {r['trials']:>6} {r['initial']:>14.7e} "
              f"{r['final']:>14.7e} {r['per_iteration']:>7.3f} {r['seconds']:>8.2f} {r['to_common']:>9.2f} "
              f"{r['wall']:>7.1f} {r['rss']:>7.0f} {r['load']:>5.2f}")
    print()
    # The measure: lieba's time to reach each Ceres configuration's
    # final cost x (1 + 1e-6), over that configuration's solve time.
    for c in (r for r in rows if r["solver"].startswith("Ceres")):
        target = c["final"] * (1 + 1e-6)
        for r in (r for r in rows if r["solver"].startswith("lieba")):
            t = next((t for cost, t in r["history"] if cost <= target), None)
            if t is None:
                print(f"  {r['solver']} does not reach {c['solver']}'s final cost {c['final']:.7e} "
                      f"within its {r['iterations']} iterations")
            else:
                print(f"  {r['solver']} reaches {c['solver']}'s final cost {c['final']:.7e} x (1+1e-6) "
                      f"after {t:.2f} s: {t / c['seconds']:.3f} of its {c['seconds']:.2f} s")
    print()
    for r in rows:
        extra = ""
        if "phases" in r:
            extra = ", ".join(f"{k} {v:.2f}" for k, v in r["phases"].items())
        elif r.get("linear_solver_seconds") is not None:
            extra = f"linear solver {r['linear_solver_seconds']:.2f} s"
        print(f"{r['solver']:<22} termination {r['termination']}; {extra}")
        if "linear_iterations" in r:
            li = r["linear_iterations"]
            print(f"{'':<22} PCG iterations per trial: {' '.join(map(str, li))} "
                  f"(median {statistics.median(li):g})")
    if a.json:
        a.json.write_text(json.dumps(dict(problem=str(path), threads=a.threads,
                                          max_iterations=a.max_iterations, rows=rows), indent=1) + "\n")


if __name__ == "__main__":
    main()
