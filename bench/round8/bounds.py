#!/usr/bin/env python3
"""Arithmetic lower bounds for issue 14's last two floors (BENCHMARKS.md,
"Round 8"): the multiply-adds that the Schur elimination and the dense
factorisation of the reduced camera system cannot avoid, divided by this
machine's measured best rate.

    python3 bench/round8/bounds.py --dino data/viff.xy \
        --bal DUBROVNIK.txt --bal LADYBUG.txt

Per point with n views and D-parameter cameras, one elimination costs
(--form lieba, the kernels of schur.rs):
  per view:  Y = E⁻¹W (9D), the right-hand side Wᵀv (3D), the diagonal
             block −WᵀY (3D², summed in full rows)
  per pair:  the pair block −W_iᵀY_j (3D²)
or, in the rank-2 form that Gauss–Newton's W = J_pᵀJ_c allows (--form
rank2, not implemented; the fewest multiply-adds we know of):
  per view:  A = J_p E⁻¹ (18), the diagonal block J_cᵀ(A J_pᵀ)J_c, lower
             triangle (12 + 4D + D(D+1)), the right-hand side (2D + 6)
  per pair:  J_cᵢᵀ(A_i J_pⱼᵀ)J_cⱼ (12 + 4D + 2D²)
and a dense Cholesky of the N = D·cameras unknowns costs N³/6 multiply-adds.

The rates are measured, not assumed: --fma-per-core is the pair kernel's
rate with its blocks in L1 (bench/round7/pair_kernel.rs: 16–17 G FMA/s per
core; 12 in L2, where the dinosaur's and ladybug's pair blocks live), and
--stream the STREAM triad that bench/compare.py prints (one pass over the
Jacobian blocks is observations × (2D + 6 + 2) doubles at that bandwidth,
208 bytes for D = 9, as compare.py counts it).
"""
import argparse
import collections


def views_per_point_bal(path):
    with open(path) as f:
        cameras, _, observations = map(int, f.readline().split())
        views = collections.Counter()
        for _ in range(observations):
            views[int(f.readline().split()[1])] += 1
    return cameras, list(views.values())


def views_per_point_xy(path):
    """viff.xy: one row per point, x y per frame, -1 -1 where missing."""
    views, cameras = [], 0
    for line in open(path):
        v = line.split()
        if not v:
            continue
        cameras = len(v) // 2
        n = sum(1 for i in range(0, len(v), 2) if float(v[i]) != -1.0)
        if n >= 2:
            views.append(n)
    return cameras, views


def elimination_fma(views, d, form):
    if form == "lieba":
        per_view = 9 * d + 3 * d + 3 * d * d
        per_pair = 3 * d * d
    else:
        per_view = 18 + 12 + 4 * d + d * (d + 1) + 2 * d + 6
        per_pair = 12 + 4 * d + 2 * d * d
    return sum(n * per_view + n * (n - 1) // 2 * per_pair for n in views)


def main():
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dino", help="the dinosaur's tracks (data/viff.xy)")
    ap.add_argument("--dino-solves", type=int, default=296,
                    help="linear solves of the paper run (the test: 296)")
    ap.add_argument("--bal", action="append", default=[], help="a BAL file (repeatable)")
    ap.add_argument("--dim", type=int, default=9, help="camera parameters (9 for both)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--fma-per-core", type=float, default=17.0,
                    help="G multiply-adds per second per core (the pair kernel in L1)")
    ap.add_argument("--stream", type=float, default=30.0,
                    help="STREAM triad, GB/s (compare.py measured 27.6–40 on this machine)")
    ap.add_argument("--form", choices=["lieba", "rank2"], default="lieba",
                    help="the elimination's multiply-adds: lieba's kernels, or the rank-2 form")
    a = ap.parse_args()
    rate = a.fma_per_core * 1e9 * a.threads
    print(f"rates: {a.fma_per_core} G FMA/s per core x {a.threads} threads; "
          f"STREAM {a.stream} GB/s; elimination as {a.form}")
    print(f"{'problem':<28} {'cams':>5} {'points':>7} {'obs':>7} {'pairs':>8} "
          f"{'elim MFMA':>10} {'elim ms':>8} {'chol MFMA':>10} {'chol ms':>8} "
          f"{'pass ms':>8} {'(elim+chol)/pass':>17}")
    problems = [(p, *views_per_point_bal(p)) for p in a.bal]
    if a.dino:
        problems.append((a.dino, *views_per_point_xy(a.dino)))
    for path, cameras, views in problems:
        obs = sum(views)
        pairs = sum(n * (n - 1) // 2 for n in views)
        elim = elimination_fma(views, a.dim, a.form)
        chol = (a.dim * cameras) ** 3 / 6
        pass_ms = obs * (2 * a.dim + 6 + 2) * 8 / (a.stream * 1e9) * 1e3
        elim_ms, chol_ms = elim / rate * 1e3, chol / rate * 1e3
        name = path.rsplit("/", 1)[-1]
        print(f"{name:<28} {cameras:>5} {len(views):>7} {obs:>7} {pairs:>8} "
              f"{elim / 1e6:>10.2f} {elim_ms:>8.3f} {chol / 1e6:>10.2f} {chol_ms:>8.3f} "
              f"{pass_ms:>8.3f} {(elim_ms + chol_ms) / pass_ms:>17.1f}")
        if path == a.dino:
            s = a.dino_solves
            print(f"  the paper run, {s} solves: elimination {elim * s / 1e9:.2f} G FMA "
                  f"= {elim * s / rate:.3f} s, factorisations {chol * s / 1e9:.2f} G FMA "
                  f"= {chol * s / rate:.3f} s at the rate above on every core")


if __name__ == "__main__":
    main()
