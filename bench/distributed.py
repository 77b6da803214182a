#!/usr/bin/env python3
"""The distributed solve against the single-machine one on the same BAL
file, on this machine (a local Ray): peak memory per shard and in the
driver, seconds per iteration, bytes moved per iteration.

    python3 bench/distributed.py FILE [--shards 1,2,4] [--max-iterations 3]
        [--threads 2] [--linear-solver auto] [--python .venv/bin/python]
        [--lieba target/release/lieba] [--json out.json]

FILE is a BAL file, e.g. the problem of BAL Final-13682's size:

    lieba synthetic --cameras 13682 --points 4400000 --views 7 big.bal

Runs, one after the other:

  lieba solve FILE --threads T --max-iterations N --quiet --json J
        (under /usr/bin/time -v: its peak RSS is the single machine's)
  python -m lieba.distributed FILE --shards K --threads T/K --max-iterations N --quiet --json J
        (a fresh local Ray each; T/K threads per shard, at least 1, so that
        K shards use the cores one machine's solve uses)

and prints per run: threads per shard, accepted iterations, final ½Σr²
(px²), the median seconds per iteration (differences of the cumulative
times in the JSON history, iteration 0 left out), the seconds spent in
communication per iteration (each request's wall time minus its busiest
shard's compute time), MiB moved per iteration (requests to and replies
from all shards), the single-machine reduced camera system's size, and the
peak RSS of each shard and of the driver (ru_maxrss of each process, from
the JSON). The last column checks the issue's bound: the largest shard's
peak against 1.3 × (single-machine peak)/K + the reduced camera system.
"""
import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
MIB = 1 << 20


def per_iteration(history):
    times = [h["seconds"] for h in history if h["accepted"]]
    steps = [b - a for a, b in zip(times, times[1:])]
    return statistics.median(steps) if steps else float("nan")


def peak_kib(stderr):
    for line in stderr.splitlines():
        if "Maximum resident set size" in line:
            return int(line.split()[-1])
    return 0


def run(cmd, json_path):
    p = subprocess.run(["/usr/bin/time", "-v", *cmd], capture_output=True, text=True)
    if p.returncode not in (0, 130):
        sys.exit(f"failed ({p.returncode}): {' '.join(cmd)}\n{p.stderr[-3000:]}")
    return json.loads(Path(json_path).read_text()), p.stderr


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("file")
    ap.add_argument("--shards", default="1,2,4")
    ap.add_argument("--max-iterations", type=int, default=3)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--linear-solver", default="auto")
    ap.add_argument("--python", default=str(ROOT / ".venv/bin/python"))
    ap.add_argument("--lieba", default=str(ROOT / "target/release/lieba"))
    ap.add_argument("--skip-single", action="store_true")
    ap.add_argument("--json", help="write the rows as JSON")
    a = ap.parse_args()
    common = ["--max-iterations", str(a.max_iterations), "--linear-solver", a.linear_solver, "--quiet"]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        single_peak = None
        if not a.skip_single:
            j = Path(tmp) / "single.json"
            s, err = run([a.lieba, "solve", a.file, "--threads", str(a.threads), *common, "--json", str(j)], j)
            single_peak = peak_kib(err) * 1024
            rows.append({"run": "one machine", "threads": a.threads, "iterations": s["iterations"],
                         "final_cost_px2": s["final_cost_px2"], "linear_solver": s["linear_solver"],
                         "seconds_per_iteration": per_iteration(s["history"]),
                         "peak_rss_bytes": single_peak})
            print(f"one machine: {json.dumps(rows[-1])}", flush=True)
        for k in [int(x) for x in a.shards.split(",")]:
            j = Path(tmp) / f"shards-{k}.json"
            t = max(1, a.threads // k)
            s, _ = run([a.python, "-m", "lieba.distributed", a.file, "--shards", str(k),
                        "--threads", str(t), *common, "--json", str(j)], j)
            d = s["distributed"]
            iters = max(1, s["iterations"])
            shard_peaks = [x["peak_rss_bytes"] for x in d["shard"]]
            row = {"run": f"{k} shards", "threads": t, "iterations": s["iterations"],
                   "final_cost_px2": s["final_cost_px2"], "linear_solver": s["linear_solver"],
                   "seconds_per_iteration": per_iteration(s["history"]),
                   "communication_seconds_per_iteration": d["communication_seconds"] / iters,
                   "bytes_per_iteration": d["bytes_per_iteration"],
                   "reduced_system_bytes": d["reduced_system_bytes"],
                   "load_seconds": d["load_seconds"],
                   "shard_peak_rss_bytes": shard_peaks, "driver_peak_rss_bytes": d["driver_peak_rss_bytes"],
                   "shard_counts": d["shard_counts"]}
            if single_peak:
                row["bound_bytes"] = 1.3 * single_peak / k + d["reduced_system_bytes"]
            rows.append(row)
            print(f"{k} shards: {json.dumps(row)}", flush=True)
    print()
    print(f"{'run':>12} {'thr':>3} {'iter':>4} {'final ½Σr²':>14} {'s/iter':>7} {'comm s/it':>9} "
          f"{'MiB/iter':>9} {'S MiB':>7} {'shard peak MiB':>18} {'driver MiB':>10} {'bound MiB':>9}")
    for r in rows:
        shard = "/".join(f"{p / MIB:.0f}" for p in r.get("shard_peak_rss_bytes", [r.get("peak_rss_bytes", 0)]))
        print(f"{r['run']:>12} {r['threads']:>3} {r['iterations']:>4} {r['final_cost_px2']:>14.6e} "
              f"{r['seconds_per_iteration']:>7.2f} {r.get('communication_seconds_per_iteration', 0):>9.2f} "
              f"{r.get('bytes_per_iteration', 0) / MIB:>9.1f} {r.get('reduced_system_bytes', 0) / MIB:>7.1f} "
              f"{shard:>18} {r.get('driver_peak_rss_bytes', 0) / MIB:>10.0f} "
              f"{r.get('bound_bytes', 0) / MIB:>9.0f}")
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=2) + "\n")


if __name__ == "__main__":
    main()
