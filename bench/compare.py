#!/usr/bin/env python3
"""lieba against its peers on BAL problems, one after the other, same threads.

For every problem it runs the selected peers and lieba (dense/auto, sparse,
iterative) and prints one table: problem, solver, threads used, initial and
final cost (0.5*sum r^2, px^2), iterations, solve seconds, peak memory, and
for lieba the time it needed to reach the strongest Ceres configuration's
final cost x (1 + 1e-6) and the ratio of that to Ceres' solve time. Below
it: the time lieba (dense) needs to reach each peer's final cost, and how
close lieba's iterations come to the memory-traffic limit (one pass over
the Jacobian blocks per iteration at the machine's triad bandwidth).

Peers (--peers, default all):
  ceres     bench/ceres's C++ driver (Ceres' BAL example setup), DENSE_SCHUR,
            SPARSE_SCHUR, ITERATIVE_SCHUR (SCHUR_JACOBI)
  pycolmap  pycolmap's bundle adjuster (COLMAP's C++ cost functions on the
            Ceres pycolmap ships), bench/peers/pycolmap_ba.py
  gtsam     GTSAM's LM as in gtsam's SFMExample_bal.py, bench/peers/gtsam_ba.py,
            twice: with the example's gauge priors (sigma 0.1) and weak ones
            (sigma 1e3, which leave the minimum as it is)
  scipy     least_squares as in the SciPy cookbook, bench/peers/scipy_ba.py
The Python peers run in bench/.venv-peers, created here from
bench/requirements-peers.txt (re-installed when that file changes).

Every peer solves lieba's observation set: observations of points behind
their camera at the start (P.z >= 0) and then unobserved points are left
out (Ceres: --drop-behind-camera; the Python peers: bench/peers/bal.py or
the same test in GTSAM's convention). Every process runs under
/usr/bin/time -v (peak RSS) with OMP/OpenBLAS/MKL threads = --threads, in
its own process group, killed after --timeout seconds.

    python3 bench/compare.py [--threads 2] [--peers ceres,pycolmap,gtsam,scipy]
                             [--timeout 900] [--lieba PATH] FILE...
(without --lieba it builds lieba with cargo; it builds Ceres' driver with
bench/ceres's cmake setup, installing Debian's libceres-dev if missing)
"""
import argparse
import hashlib
import json
import os
import re
import signal
import statistics
import subprocess
import sys
import tempfile
import venv
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BENCH = ROOT / "bench"
LIEBA = ROOT / "target" / "release" / "lieba"
CERES = BENCH / "ceres" / "build" / "bal_ceres"
PEERS = BENCH / "peers"
VENV = BENCH / ".venv-peers"
REQUIREMENTS = BENCH / "requirements-peers.txt"
TRIAD = PEERS / "build" / "triad"
ALL_PEERS = ("ceres", "pycolmap", "gtsam", "scipy")
# Bytes of one pass over the Jacobian blocks, per observation: a 2x9 camera
# block and a 2x3 point block in f64 (192 B) and the 2 residuals (16 B).
BYTES_PER_OBSERVATION = (2 * 9 + 2 * 3 + 2) * 8


class Failed(Exception):
    pass


def peak_rss_mb(stderr: str) -> float:
    m = re.search(r"Maximum resident set size \(kbytes\): (\d+)", stderr)
    return int(m.group(1)) / 1024 if m else float("nan")


def run_timed(cmd, threads, timeout):
    """Run cmd under /usr/bin/time -v in its own process group; kill the group after timeout s."""
    env = dict(os.environ, OMP_NUM_THREADS=str(threads), OPENBLAS_NUM_THREADS=str(threads),
               MKL_NUM_THREADS=str(threads))
    p = subprocess.Popen(["/usr/bin/time", "-v"] + [str(c) for c in cmd], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, env=env, start_new_session=True)
    try:
        out, err = p.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        p.communicate()
        raise Failed(f"timeout after {timeout:g} s")
    if p.returncode != 0:
        tail = (out + err.split("\tCommand being timed:")[0]).strip().splitlines()[-3:]
        raise Failed(f"exit {p.returncode}: " + " | ".join(tail))
    return out, err


def result_fields(out):
    m = re.search(r"^RESULT .*", out, re.M)
    if not m:
        raise Failed("no RESULT line")
    return dict(kv.split("=", 1) for kv in m.group(0).split()[1:])


def run_lieba(lieba, path, solver, threads, timeout):
    with tempfile.TemporaryDirectory() as d:
        j = Path(d) / "s.json"
        _, err = run_timed([lieba, "solve", path, "--threads", threads, "--quiet", "--linear-solver", solver,
                            "--json", j], threads, timeout)
        s = json.loads(j.read_text())
    accepted = [h for h in s["history"] if h["accepted"]]
    per_iteration = [b["seconds"] - a["seconds"] for a, b in zip(accepted, accepted[1:])]
    return dict(solver=f"lieba {s['linear_solver']}", threads=s["threads"], initial=s["initial_cost_px2"],
                final=s["final_cost_px2"], iterations=s["iterations"], seconds=s["seconds"]["total"],
                rss=peak_rss_mb(err), history=[(h["cost_px2"], h["seconds"]) for h in accepted],
                per_iteration=per_iteration, observations=s["num_observations"])


def run_ceres(path, solver, threads, timeout):
    out, err = run_timed([CERES, path, "--linear-solver", solver, "--threads", threads, "--drop-behind-camera"],
                         threads, timeout)
    f = result_fields(out)
    return dict(solver=f"Ceres {solver.upper()}", threads=threads, initial=float(f["initial_cost"]),
                final=float(f["final_cost"]), iterations=int(f["iterations"]),
                seconds=float(f["total_seconds"]), rss=peak_rss_mb(err))


def run_python_peer(name, path, threads, timeout, extra=(), label=None):
    script = {"pycolmap": "pycolmap_ba.py", "gtsam": "gtsam_ba.py", "scipy": "scipy_ba.py"}[name]
    out, err = run_timed([VENV / "bin" / "python", PEERS / script, path, "--threads", threads, *extra],
                         threads, timeout)
    f = result_fields(out)
    label = label or {"pycolmap": "pycolmap " + f.get("linear_solver", ""), "gtsam": "GTSAM LM",
                      "scipy": "SciPy trf cookbook"}[name]
    return dict(solver=label, threads=int(f.get("threads_used", threads)), initial=float(f["initial_cost"]),
                final=float(f["final_cost"]), iterations=int(f["iterations"]),
                seconds=float(f["total_seconds"]), rss=peak_rss_mb(err), fields=f)


def ensure_ceres():
    if subprocess.run(["dpkg", "-s", "libceres-dev"], capture_output=True).returncode != 0 \
            or not Path("/usr/bin/time").exists():
        sudo = [] if os.geteuid() == 0 else ["sudo"]
        env = {"DEBIAN_FRONTEND": "noninteractive", "PATH": "/usr/sbin:/usr/bin:/sbin:/bin"}
        subprocess.run(sudo + ["apt-get", "update"], check=True, env=env)
        subprocess.run(sudo + ["apt-get", "install", "-y", "libceres-dev", "time"], check=True, env=env)
    if not CERES.exists():
        subprocess.run(["cmake", "-S", str(CERES.parent.parent), "-B", str(CERES.parent),
                        "-DCMAKE_BUILD_TYPE=Release"], check=True, capture_output=True)
        subprocess.run(["cmake", "--build", str(CERES.parent), "-j"], check=True, capture_output=True)


def ensure_venv():
    """bench/.venv-peers with bench/requirements-peers.txt, re-installed when that file changes."""
    stamp = VENV / "requirements.sha256"
    digest = hashlib.sha256(REQUIREMENTS.read_bytes()).hexdigest()
    if stamp.exists() and stamp.read_text().strip() == digest:
        return
    print(f"installing {REQUIREMENTS.relative_to(ROOT)} into {VENV.relative_to(ROOT)}", file=sys.stderr)
    try:
        venv.create(VENV, with_pip=True, clear=True)
    except Exception:  # Debian without python3-venv
        sudo = [] if os.geteuid() == 0 else ["sudo"]
        env = {"DEBIAN_FRONTEND": "noninteractive", "PATH": "/usr/sbin:/usr/bin:/sbin:/bin"}
        subprocess.run(sudo + ["apt-get", "update"], check=True, env=env)
        subprocess.run(sudo + ["apt-get", "install", "-y", "python3-venv"], check=True, env=env)
        venv.create(VENV, with_pip=True, clear=True)
    subprocess.run([VENV / "bin" / "python", "-m", "pip", "install", "--quiet", "-r", REQUIREMENTS], check=True)
    stamp.write_text(digest + "\n")


def bandwidth(threads):
    """Best-of-10 STREAM-triad bandwidth (bytes/s) over 3 x 512 MiB, with --threads OpenMP threads."""
    src = PEERS / "triad.c"
    if not TRIAD.exists() or TRIAD.stat().st_mtime < src.stat().st_mtime:
        TRIAD.parent.mkdir(exist_ok=True)
        subprocess.run(["gcc", "-O3", "-march=native", "-fopenmp", str(src), "-o", str(TRIAD)], check=True)
    out = subprocess.run([TRIAD, "512", "10"], capture_output=True, text=True, check=True,
                         env=dict(os.environ, OMP_NUM_THREADS=str(threads))).stdout
    return float(re.search(r"GBps=([\d.]+)", out).group(1)) * 1e9


def lieba_reach(history, target):
    return next((s for c, s in history if c <= target), None)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--peers", default=",".join(ALL_PEERS), help=f"comma-separated subset of {','.join(ALL_PEERS)}")
    ap.add_argument("--timeout", type=float, default=900, help="seconds per run before it is killed")
    ap.add_argument("--lieba", type=Path, help="lieba binary to use (default: cargo build --release)")
    ap.add_argument("files", nargs="+")
    a = ap.parse_args()
    peers = [p for p in a.peers.split(",") if p]
    bad = [p for p in peers if p not in ALL_PEERS]
    if bad:
        ap.error(f"unknown peers {bad}; choose from {ALL_PEERS}")
    if a.lieba:
        lieba = a.lieba.resolve()
    else:
        subprocess.run(["cargo", "build", "--release", "--quiet", "-p", "lieba-cli"], cwd=ROOT, check=True)
        lieba = LIEBA
    if "ceres" in peers:
        ensure_ceres()
    if set(peers) - {"ceres"}:
        ensure_venv()
        v = subprocess.run([VENV / "bin" / "python", "-c",
                            "import importlib.metadata, numpy, scipy, pycolmap, gtsam; print('numpy', numpy.__version__, 'scipy', "
                            "scipy.__version__, 'pycolmap', pycolmap.__version__, '(Ceres', "
                            "pycolmap.__ceres_version__ + ')', 'gtsam', importlib.metadata.version('gtsam'))"],
                           capture_output=True, text=True)
        print("peers:", v.stdout.strip() or v.stderr.strip().splitlines()[-1])
    bw_before = bandwidth(a.threads)
    print(f"threads {a.threads}; cost = 0.5*sum r^2 (px^2); seconds = solve only")
    print(f"{'problem':<20} {'solver':<24} {'thr':>3} {'initial':>13} {'final':>13} {'iter':>5} {'seconds':>8}"
          f" {'RSS MB':>7} {'to Ceres cost':>13} {'ratio':>6}")
    traffic = []
    for f in a.files:
        name = Path(f).name.replace("-pre.txt", "")
        rows, failures = [], []

        def attempt(label, fn, *args):
            try:
                rows.append(fn(*args))
            except Failed as e:
                failures.append((label, str(e)))

        for p in peers:
            if p == "ceres":
                for s in ("dense_schur", "sparse_schur", "iterative_schur"):
                    attempt(f"Ceres {s.upper()}", run_ceres, f, s, a.threads, a.timeout)
            elif p == "gtsam":
                # the example's priors (sigma 0.1 on camera 0's 9 parameters
                # and on the first point) and weak ones (sigma 1e3)
                attempt("GTSAM LM", run_python_peer, p, f, a.threads, a.timeout, (), "GTSAM LM example prior")
                attempt("GTSAM LM weak prior", run_python_peer, p, f, a.threads, a.timeout,
                        ("--prior-sigma", "1e3"), "GTSAM LM weak prior")
            else:
                attempt(p, run_python_peer, p, f, a.threads, a.timeout)
        for s in ("auto", "sparse", "iterative"):
            attempt(f"lieba {s}", run_lieba, lieba, f, s, a.threads, a.timeout)
        lieba_rows = [r for r in rows if "history" in r]
        peer_rows = [r for r in rows if "history" not in r]
        # The strongest Ceres configuration (bench/ceres's driver, else any
        # peer): the fastest of those reaching the lowest cost to 1e-6.
        ceres = [r for r in peer_rows if r["solver"].startswith("Ceres ")] or peer_rows
        strongest = None
        if ceres:
            best = min(c["final"] for c in ceres)
            strongest = min((c for c in ceres if c["final"] <= best * (1 + 1e-6)), key=lambda c: c["seconds"])
        for r in rows:
            reach, ratio = "", ""
            if "history" in r and strongest:
                t = lieba_reach(r["history"], strongest["final"] * (1 + 1e-6))
                reach = "never" if t is None else f"{t:.3f}"
                ratio = "" if t is None else f"{t / strongest['seconds']:.2f}"
            print(f"{name:<20} {r['solver']:<24} {r['threads']:>3} {r['initial']:>13.6e} {r['final']:>13.6e}"
                  f" {r['iterations']:>5} {r['seconds']:>8.3f} {r['rss']:>7.1f} {reach:>13} {ratio:>6}")
        for label, why in failures:
            print(f"{name:<20} {label:<24} FAILED: {why}")
        if strongest:
            print(f"  (ratio = lieba's time to reach {strongest['solver']}'s final cost x (1+1e-6) / its solve time)")
        ref = next((r for r in lieba_rows if r["solver"] == "lieba dense"), lieba_rows[0] if lieba_rows else None)
        if ref:
            for r in peer_rows:
                t = lieba_reach(ref["history"], r["final"] * (1 + 1e-6))
                if t is None:
                    print(f"  {ref['solver']} never reaches {r['solver']}'s final cost {r['final']:.6e}")
                else:
                    print(f"  {ref['solver']} reaches {r['solver']}'s final cost {r['final']:.6e} x (1+1e-6) after"
                          f" {t:.3f} s: {t / r['seconds']:.3f} of its {r['seconds']:.3f} s")
        traffic += [(name, r) for r in lieba_rows if r["per_iteration"]]
    bw_after = bandwidth(a.threads)
    bw = max(bw_before, bw_after)
    print(f"\nmemory-traffic limit: STREAM triad with {a.threads} threads {bw_before / 1e9:.1f} GB/s before the"
          f" runs, {bw_after / 1e9:.1f} GB/s after; limit = one pass over the Jacobian blocks per iteration,"
          f" obs x {BYTES_PER_OBSERVATION} B (2x9 + 2x3 blocks + 2 residuals, f64) at {bw / 1e9:.1f} GB/s;"
          f" iteration = time between accepted steps (rejected trials included)")
    print(f"{'problem':<20} {'solver':<24} {'MB/pass':>8} {'limit ms':>9} {'median ms':>10} {'x limit':>8}")
    for name, r in traffic:
        mb = r["observations"] * BYTES_PER_OBSERVATION
        med = statistics.median(r["per_iteration"])
        print(f"{name:<20} {r['solver']:<24} {mb / 1e6:>8.2f} {mb / bw * 1e3:>9.3f} {med * 1e3:>10.2f}"
              f" {med / (mb / bw):>8.1f}")


if __name__ == "__main__":
    sys.exit(main())
