#!/usr/bin/env python3
"""lieba against Ceres on BAL problems, one after the other, same threads.

For every problem and every configuration it runs lieba (`lieba solve FILE
--json`) and the Ceres driver of bench/ceres (Ceres' BAL setup: one 2x9x3
block per observation, points eliminated first) and prints one table:
problem, solver, threads, initial and final cost (0.5*sum r^2, px^2),
iterations, solve seconds, peak memory, and for lieba the time it needed to
reach the strongest Ceres configuration's final cost x (1 + 1e-6), and the
ratio of that to Ceres' solve time.

Ceres keeps observations of points behind their camera; lieba's reader
leaves them out. Ceres runs with --drop-behind-camera so that both solve
the same problem.

    python3 bench/compare.py [--threads 2] FILE...
(builds lieba with cargo and Ceres' driver with bench/ceres/run.sh's cmake
setup, installing Debian's libceres-dev if missing)
"""
import argparse
import json
import re
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
LIEBA = ROOT / "target" / "release" / "lieba"
CERES = ROOT / "bench" / "ceres" / "build" / "bal_ceres"


def peak_rss_mb(stderr: str) -> float:
    m = re.search(r"Maximum resident set size \(kbytes\): (\d+)", stderr)
    return int(m.group(1)) / 1024 if m else float("nan")


def run_lieba(path, solver, threads):
    with tempfile.TemporaryDirectory() as d:
        j = Path(d) / "s.json"
        p = subprocess.run(["/usr/bin/time", "-v", str(LIEBA), "solve", str(path), "--threads", str(threads),
                            "--quiet", "--linear-solver", solver, "--json", str(j)],
                           capture_output=True, text=True, check=True)
        s = json.loads(j.read_text())
    history = [(h["cost_px2"], h["seconds"]) for h in s["history"] if h["accepted"]]
    return dict(solver=f"lieba {s['linear_solver']}", initial=s["initial_cost_px2"], final=s["final_cost_px2"],
                iterations=s["iterations"], seconds=s["seconds"]["total"], rss=peak_rss_mb(p.stderr),
                history=history)


def run_ceres(path, solver, threads):
    p = subprocess.run(["/usr/bin/time", "-v", str(CERES), str(path), "--linear-solver", solver,
                        "--threads", str(threads), "--drop-behind-camera"],
                       capture_output=True, text=True, check=True)
    out = p.stdout + p.stderr
    m = re.search(r"RESULT .*", out)
    fields = dict(kv.split("=", 1) for kv in m.group(0).split()[1:])
    return dict(solver=f"Ceres {solver.upper()}", initial=float(fields["initial_cost"]),
                final=float(fields["final_cost"]), iterations=int(fields["iterations"]),
                seconds=float(fields["total_seconds"]), rss=peak_rss_mb(out))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("files", nargs="+")
    a = ap.parse_args()
    subprocess.run(["cargo", "build", "--release", "--quiet", "-p", "lieba-cli"], cwd=ROOT, check=True)
    if subprocess.run(["dpkg", "-s", "libceres-dev"], capture_output=True).returncode != 0:
        sudo = [] if subprocess.run(["id", "-u"], capture_output=True, text=True).stdout.strip() == "0" else ["sudo"]
        env = {"DEBIAN_FRONTEND": "noninteractive", "PATH": "/usr/sbin:/usr/bin:/sbin:/bin"}
        subprocess.run(sudo + ["apt-get", "update"], check=True, env=env)
        subprocess.run(sudo + ["apt-get", "install", "-y", "libceres-dev", "time"], check=True, env=env)
    if not CERES.exists():
        subprocess.run(["cmake", "-S", str(CERES.parent.parent), "-B", str(CERES.parent),
                        "-DCMAKE_BUILD_TYPE=Release"], check=True, capture_output=True)
        subprocess.run(["cmake", "--build", str(CERES.parent), "-j"], check=True, capture_output=True)
    print(f"threads {a.threads}; cost = 0.5*sum r^2 (px^2); seconds = solve only")
    print(f"{'problem':<28} {'solver':<24} {'initial':>13} {'final':>13} {'iter':>5} {'seconds':>8} {'RSS MB':>7}"
          f" {'to Ceres cost':>13} {'ratio':>6}")
    for f in a.files:
        name = Path(f).name.replace("-pre.txt", "")
        ceres = [run_ceres(f, s, a.threads) for s in ("dense_schur", "sparse_schur", "iterative_schur")]
        lieba = [run_lieba(f, s, a.threads) for s in ("auto", "sparse", "iterative")]
        # The strongest Ceres configuration: the fastest of those reaching
        # the lowest cost to 1e-6.
        best = min(c["final"] for c in ceres)
        strongest = min((c for c in ceres if c["final"] <= best * (1 + 1e-6)), key=lambda c: c["seconds"])
        target = strongest["final"] * (1 + 1e-6)
        for r in ceres + lieba:
            reach, ratio = "", ""
            if "history" in r:
                t = next((s for c, s in r["history"] if c <= target), None)
                reach = "never" if t is None else f"{t:.3f}"
                ratio = "" if t is None else f"{t / strongest['seconds']:.2f}"
            print(f"{name:<28} {r['solver']:<24} {r['initial']:>13.6e} {r['final']:>13.6e} {r['iterations']:>5}"
                  f" {r['seconds']:>8.3f} {r['rss']:>7.1f} {reach:>13} {ratio:>6}")
        print(f"{'':<28} (ratio = lieba's time to reach {strongest['solver']}'s final cost x (1+1e-6) / its solve time)")


if __name__ == "__main__":
    sys.exit(main())
