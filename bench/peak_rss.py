#!/usr/bin/env python3
"""Peak memory of several lieba binaries on the bench problems, interleaved.

    python3 bench/peak_rss.py [--rounds 3] [--threads 2] [--bal DIR] [--ring FILE]
                              LABEL=PATH [LABEL=PATH ...]

Runs, round after round and binary after binary (so that they share the
machine's state), each configuration under /usr/bin/time and prints the
peak resident set size (MB, min-max over the rounds) per configuration and
binary:
  version      `lieba --version` (the binary's own pages, no problem data)
  dino, dino paper   the bundled dinosaur, default and paper strategies
  ladybug, dubrovnik (dense/auto, sparse, iterative)
               BAL's problem-49-7776-pre.txt and problem-16-22106-pre.txt
               under --bal DIR (or $LIEBA_BAL_DIR), in DIR/ladybug/ and
               DIR/dubrovnik/ or DIR itself; skipped, and said so, if absent
  ring         --ring FILE, 3 iterations, sparse (e.g. the file of
               `lieba synthetic --cameras 1000 --points 200000 --views 6
               --seed 1`); skipped without --ring

The binaries' own pages count in the RSS, and how many the kernel maps per
fault depends on how the file sits in the page cache: the same binary,
freshly copied, read 0.5 MB more for `--version` (and 1.5-2 MB more on a
solve) than its older copy. So that every binary is in the same state,
each round starts by dropping the page cache (`sync; echo 3 >
/proc/sys/vm/drop_caches`, as root) or, where that is not allowed, runs
fresh copies of the binaries made for that round.
"""
import argparse
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path


def find(bal, folder, name):
    for p in (bal / folder / name, bal / name):
        if p.is_file():
            return p
    return None


def peak_mb(cmd):
    with tempfile.NamedTemporaryFile(mode="r") as out:
        subprocess.run(
            ["/usr/bin/time", "-o", out.name, "-f", "%M", *cmd],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            check=False,
        )
        lines = [l for l in open(out.name).read().split("\n") if l.strip().isdigit()]
        return int(lines[-1]) / 1024 if lines else float("nan")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--bal", default=os.environ.get("LIEBA_BAL_DIR"))
    ap.add_argument("--ring")
    ap.add_argument("binaries", nargs="+", metavar="LABEL=PATH")
    args = ap.parse_args()
    if not Path("/usr/bin/time").exists():
        sys.exit("peak_rss.py: needs /usr/bin/time (Debian: apt-get install time)")
    bins = [b.split("=", 1) if "=" in b else (Path(b).name, b) for b in args.binaries]
    t = ["--threads", str(args.threads), "--quiet"]
    configs = [("version", ["--version"]), ("dino", ["solve", *t]),
               ("dino paper", ["solve", "--strategy", "paper", "--gauge-axis", "y", *t])]
    bal = Path(args.bal) if args.bal else None
    for label, folder, name in (("ladybug", "ladybug", "problem-49-7776-pre.txt"),
                                ("dubrovnik", "dubrovnik", "problem-16-22106-pre.txt")):
        path = find(bal, folder, name) if bal else None
        if path is None:
            print(f"skipped {label}: {name} not found (--bal DIR or LIEBA_BAL_DIR)")
            continue
        for solver in ("dense", "sparse", "iterative"):
            extra = [] if solver == "dense" else ["--linear-solver", solver]
            configs.append((f"{label} {solver}", ["solve", str(path), *t, *extra]))
    if args.ring:
        configs.append(("ring sparse, 3 it", ["solve", args.ring, *t, "--linear-solver", "sparse",
                                              "--max-iterations", "3"]))
    else:
        print("skipped ring: no --ring FILE")
    drop = os.access("/proc/sys/vm/drop_caches", os.W_OK)
    peaks = {}
    with tempfile.TemporaryDirectory() as scratch:
        for r in range(args.rounds):
            if drop:
                subprocess.run(["sync"], check=True)
                Path("/proc/sys/vm/drop_caches").write_text("3\n")
                paths = [path for _, path in bins]
            else:
                paths = []
                for k, (_, path) in enumerate(bins):
                    copy = Path(scratch) / f"round{r}-{k}"
                    shutil.copy2(path, copy)
                    paths.append(str(copy))
            for name, cmd in configs:
                for (label, _), path in zip(bins, paths):
                    peaks.setdefault((name, label), []).append(peak_mb([path, *cmd]))
    state = "page cache dropped before each round" if drop else "fresh copies each round"
    print(f"peak RSS, MB (min-max of {args.rounds} rounds, {args.threads} threads; {state})")
    print(f"{'configuration':<22}" + "".join(f"{label:>18}" for label, _ in bins))
    for name, _ in configs:
        cells = []
        for label, _ in bins:
            v = peaks[(name, label)]
            cells.append(f"{min(v):8.1f}-{max(v):<8.1f}".rjust(18))
        print(f"{name:<22}" + "".join(cells))


if __name__ == "__main__":
    main()
