"""``python -m lieba.distributed FILE --shards K [--address ADDRESS]``: the
distributed solve of a BAL file or a COLMAP model from the shell, with the ``lieba solve``
options that apply (the solver's, with lieba solve's flags, from the
library's one list of them) and the same ``--json`` and ``--output DIR``
(``DIR/problem.txt`` for a BAL file, the model's files for a COLMAP model).
Exit status as lieba solve's: 0 on success, 1 on an error (named on stderr),
3 when the summary doubts the result (written all the same), 130 when
interrupted (the best state is written)."""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile

from .. import _lieba
from . import solve

def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m lieba.distributed",
        description="Exact distributed bundle adjustment of a BAL file or a COLMAP model over Ray actors "
                    "(docs/distributed.md).")
    p.add_argument("file", help="a BAL file or a COLMAP model's directory; every shard reads its "
                                "part itself (the path must be the same on every machine of the "
                                "cluster)")
    p.add_argument("--shards", type=int, default=2, help="number of shards (Ray actors), default 2")
    p.add_argument("--address", default=None,
                   help='Ray cluster: "auto" (this machine is part of one), "ray://HOST:10001"; '
                        "default: start a Ray on this machine")
    p.add_argument("--checkpoint-every", type=int, default=1, metavar="N",
                   help="keep the shards' state every N accepted steps (a restarted shard "
                        "replays from there), default 1")
    p.add_argument("--cpus-per-shard", type=float, default=0, metavar="X",
                   help="CPUs Ray reserves per shard, default 0")
    p.add_argument("--json", metavar="PATH", help="write the summary as JSON (as lieba solve)")
    p.add_argument("--output", metavar="DIR",
                   help="write the refined problem into DIR, as lieba solve --output does: "
                        "DIR/problem.txt for a BAL file, the COLMAP model's files for a model")
    p.add_argument("--quiet", action="store_true", help="no iteration table")
    # The solver's flags are lieba solve's, from the library's one table of
    # options (names, flags, switches' values, help).
    flags = {name: (flag, sets) for name, flag, sets in _lieba.option_flags()}
    for name, kind, default, help_ in _lieba.option_specs():
        flag, sets = flags[name]
        flag = "--" + flag
        text = f"{help_} (default {default})" if default else help_
        if kind == "switch":
            p.add_argument(flag, dest=name, action="store_const", const=sets, default=None,
                           help=help_)
        elif kind.startswith("choice:"):
            p.add_argument(flag, dest=name, choices=kind[7:].split("|"), default=None, help=text)
        elif kind == "count":
            p.add_argument(flag, dest=name, type=int, default=None, metavar="N", help=text)
        elif kind == "number":
            p.add_argument(flag, dest=name, type=float, default=None, metavar="X", help=text)
        else:
            p.add_argument(flag, dest=name, default=None, help=text)
    return p


def _write_atomic(path: str, text: str) -> None:
    directory = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(dir=directory, prefix="." + os.path.basename(path) + ".")
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    options = {name: getattr(args, name) for name, *_ in _lieba.option_specs()
               if getattr(args, name, None) is not None}

    def table(r):
        if not args.quiet:
            e = "-" if r["e_px"] is None else f"{r['e_px']:.6f}"
            print(f"{r['iteration']:5d} {e:>12} {r['damping']:10.3e} "
                  f"{'yes' if r['accepted'] else 'no':>4} {r['seconds']:8.2f} s", flush=True)
        return True

    if not args.quiet:
        print(f"{'iter':>5} {'e (px)':>12} {'damping':>10} {'acc':>4} {'time':>10}")
    output = args.output
    if output is not None and not os.path.isdir(args.file):
        # A BAL file: DIR/problem.txt, as lieba solve --output DIR writes it.
        try:
            os.makedirs(output, exist_ok=True)
        except OSError as e:
            print(f"lieba.distributed: error: --output {output}: {e}", file=sys.stderr)
            return 1
        output = os.path.join(output, "problem.txt")
    import warnings as _warnings
    from .. import ResultWarning
    # Every warning is said on stderr, as lieba solve says them; a doubt
    # about the result ends with status 3, as for lieba solve.
    with _warnings.catch_warnings(record=True) as caught:
        _warnings.simplefilter("always")
        try:
            result = solve(args.file, shards=args.shards, address=args.address, callback=table,
                           output=output, checkpoint_every=args.checkpoint_every,
                           cpus_per_shard=args.cpus_per_shard, **options)
        except (OSError, ValueError, RuntimeError, ImportError) as e:
            print(f"lieba.distributed: error: {e}", file=sys.stderr)
            return 1
    for w in caught:
        print(f"lieba.distributed: warning: {w.message}", file=sys.stderr)
    doubtful = any(issubclass(w.category, ResultWarning) for w in caught)
    s, d = result.summary, result.stats
    print(f"{s.termination['reason']}: {s.iterations} iterations, cost {s.initial_cost_px2:.6e} -> "
          f"{s.final_cost_px2:.6e} px², {s.seconds['total']:.2f} s")
    mib = 1 << 20
    print(f"{d['shards']} shards: {d['bytes_per_iteration'] / mib:.2f} MiB moved per iteration "
          f"(reduced camera system {d['reduced_system_bytes'] / mib:.2f} MiB), "
          f"{d['communication_seconds']:.2f} s in communication, driver peak "
          f"{d['driver_peak_rss_bytes'] / mib:.0f} MiB, shards' peak "
          + ", ".join(f"{x['peak_rss_bytes'] / mib:.0f}" for x in d["shard"]) + " MiB")
    if args.json:
        _write_atomic(args.json, json.dumps(s.to_dict(), indent=2) + "\n")
    if result.interrupted:
        return 130
    if doubtful:
        print("lieba.distributed: the result is doubtful; the outputs are written, exit status 3",
              file=sys.stderr)
        return 3
    return 0


if __name__ == "__main__":
    sys.exit(main())
