#!/usr/bin/env python3
"""Peer benchmark: SciPy ``least_squares`` on the Kanatani-Sugaya dinosaur BA.

What it measures
----------------
The same bundle-adjustment problem that lieba solves (the Oxford "dinosaur"
sequence, 36 cameras, 4983 points, 16432 observations, set up as in
Kanatani & Sugaya's paper), solved with ``scipy.optimize.least_squares``
the way SciPy's cookbook "Large-scale bundle adjustment in scipy" does it
(method='trf', x_scale='jac', sparse Jacobian, LSMR trust-region solver),
except that the Jacobian is analytic (a scipy.sparse CSR matrix) rather than
a finite-difference one, because lieba uses analytic derivatives too.

For every configuration it reports the initial and final RMS reprojection
error ``e = f0*sqrt(E/(2n - 15266))`` (E = sum of (residual_px/f0)^2), the
final cost 0.5*sum(residual_px^2), nfev/njev, the wall-clock time of the
solve only (time.perf_counter around least_squares; reading the data and
computing initial values are not timed) and the peak RSS of the process.

Model (f0 = 600)
----------------
Camera k: focal length f, principal point (u0, v0), optical centre t (world)
and rotation R whose columns are the camera axes in world coordinates.
a = R^T (X - t);  x = f a1/a3 + u0,  y = f a2/a3 + v0;  residual in pixels.
SciPy has no manifold support, so the rotation is R = exp([w]x) R_init with a
rotation vector w per camera starting at 0 (Rodrigues' formula).

Initial values: each P = (Q|q) is decomposed (negated if det Q < 0;
t = -Q^-1 q; (QQ^T)^-1 = C^T C Cholesky with C upper; R = (CQ)^T;
K = C^-1 scaled to K[2,2] = 1; f = (K00 + K11)/2, u0 = K02, v0 = K12, skew
dropped). Points are triangulated linearly with P' = K' R^T [I | -t],
K' = [[f,0,u0],[0,f,v0],[0,0,f0]]. Gauge: camera 1 gets R = I, t = 0, and the
scale makes t2[Y] = 1; then camera 1's rotation and centre and camera 2's
t_y are held fixed, leaving 15266 unknowns.  The initial e must be
3.276985 px (reference 3.276985068650436).

Configurations
--------------
cookbook : ftol=1e-4, everything else as in the SciPy cookbook (lsmr).
tight    : ftol=xtol=gtol=1e-10, max_nfev=300 -- the best e SciPy reaches.
Optional extras, for reference only (not the peer numbers):
tight-inner (--with-inner-tight): 'tight' with LSMR atol=btol=1e-8 instead
           of SciPy's default 1e-6 inner tolerance, max_nfev=100.
cookbook-fd (--with-fd): the literal cookbook, finite-difference Jacobian
           with jac_sparsity.
With an analytic Jacobian, jac_sparsity is not needed (SciPy uses it only
for finite differences); the returned CSR matrix carries the pattern.

Usage
-----
  .venv/bin/python scipy_dino.py [--tracks viff.xy] [--projections P.txt]
      [--threads 2] [--json out.json] [--check-jacobian]
      [--with-inner-tight] [--with-fd]
"""

import argparse
import os
import sys
from pathlib import Path

DATA_DIR = Path(__file__).resolve().parent.parent / "data"
F0 = 600.0
REFERENCE_INITIAL_E = 3.276985068650436


def parse_args():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--tracks", type=Path, default=DATA_DIR / "viff.xy",
                   help="viff.xy: rows of x1 y1 ... x36 y36, -1 -1 = missing")
    p.add_argument("--projections", type=Path,
                   default=DATA_DIR / "dino_Ps_108x4.txt",
                   help="36 stacked 3x4 projection matrices (108x4)")
    p.add_argument("--threads", type=int, default=2,
                   help="BLAS/OpenMP threads (set before numpy is imported)")
    p.add_argument("--json", type=Path, default=None,
                   help="write the results as JSON to this path")
    p.add_argument("--check-jacobian", action="store_true",
                   help="compare the analytic Jacobian with finite differences")
    p.add_argument("--with-fd", action="store_true",
                   help="also run the literal cookbook (finite-difference "
                        "Jacobian with jac_sparsity)")
    p.add_argument("--with-inner-tight", action="store_true",
                   help="also run 'tight' with LSMR atol=btol=1e-8 (slow: "
                        "4-7 min; shows what tighter inner solves buy)")
    return p.parse_args()


# The thread count must be fixed before numpy/scipy load their BLAS.
ARGS = parse_args() if __name__ == "__main__" else None
if ARGS is not None:
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                "BLIS_NUM_THREADS", "VECLIB_MAXIMUM_THREADS",
                "NUMEXPR_NUM_THREADS"):
        os.environ[var] = str(ARGS.threads)

import json  # noqa: E402
import resource  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
import scipy  # noqa: E402
import scipy.sparse as sp  # noqa: E402
from scipy.optimize import least_squares  # noqa: E402


# --------------------------------------------------------------------------
# Data
# --------------------------------------------------------------------------
def load_problem(tracks_path, proj_path):
    """Return (Ps [m,3,4], cam_idx, pt_idx, obs [n,2]) from the two files."""
    tracks = np.loadtxt(tracks_path)
    Ps = np.loadtxt(proj_path).reshape(-1, 3, 4)
    n_pts, n_cols = tracks.shape
    assert n_cols == 2 * Ps.shape[0], "tracks and projections disagree"
    xy = tracks.reshape(n_pts, -1, 2)                 # [point, camera, 2]
    seen = ~((xy[:, :, 0] == -1) & (xy[:, :, 1] == -1))
    pt_idx, cam_idx = np.nonzero(seen)                # sorted by point
    return Ps, cam_idx, pt_idx, xy[pt_idx, cam_idx]


# --------------------------------------------------------------------------
# Initial values
# --------------------------------------------------------------------------
def decompose(P):
    """P = (Q|q) -> (f, u0, v0, t, R) as in the paper's Appendix A."""
    if np.linalg.det(P[:, :3]) < 0:
        P = -P
    Q, q = P[:, :3], P[:, 3]
    t = -np.linalg.solve(Q, q)
    C = np.linalg.cholesky(np.linalg.inv(Q @ Q.T)).T  # (QQ^T)^-1 = C^T C
    R = (C @ Q).T
    K = np.linalg.inv(C)
    K = K / K[2, 2]
    return 0.5 * (K[0, 0] + K[1, 1]), K[0, 2], K[1, 2], t, R


def triangulate(intr, ts, Rs, cam_idx, pt_idx, obs, n_pts):
    """Linear LS triangulation with P' = K' R^T [I | -t], K'[2,2] = f0."""
    Pm = np.empty((len(ts), 3, 4))
    for k, ((f, u0, v0), t, R) in enumerate(zip(intr, ts, Rs)):
        Kp = np.array([[f, 0, u0], [0, f, v0], [0, 0, F0]])
        Pm[k] = Kp @ R.T @ np.hstack([np.eye(3), -t[:, None]])
    P = Pm[cam_idx]
    rows_x = obs[:, 0:1] * P[:, 2] - F0 * P[:, 0]     # [n, 4]
    rows_y = obs[:, 1:2] * P[:, 2] - F0 * P[:, 1]
    X = np.empty((n_pts, 3))
    starts = np.searchsorted(pt_idx, np.arange(n_pts + 1))
    for i in range(n_pts):
        s = slice(starts[i], starts[i + 1])
        A = np.vstack([rows_x[s], rows_y[s]])
        X[i] = np.linalg.lstsq(A[:, :3], -A[:, 3], rcond=None)[0]
    return X


def initial_state(Ps, cam_idx, pt_idx, obs):
    """Decompose, triangulate and fix the gauge (R1 = I, t1 = 0, t2[Y] = 1)."""
    dec = [decompose(P) for P in Ps]
    intr = np.array([d[:3] for d in dec])
    ts = np.array([d[3] for d in dec])
    Rs = np.array([d[4] for d in dec])
    X = triangulate(intr, ts, Rs, cam_idx, pt_idx, obs, pt_idx.max() + 1)
    R1, t1 = Rs[0], ts[0]
    s = (R1.T @ (ts[1] - t1))[1]
    X = (X - t1) @ R1 / s                             # R1^T (X - t1) / s
    ts = (ts - t1) @ R1 / s
    Rs = np.einsum("ji,kjl->kil", R1, Rs)             # R1^T R_k
    return intr, ts, Rs, X


# --------------------------------------------------------------------------
# The least-squares problem
# --------------------------------------------------------------------------
def rodrigues(w):
    """Batched exp([w]x) for w of shape [m, 3]."""
    th = np.linalg.norm(w, axis=1)
    small = th < 1e-8
    ths = np.where(small, 1.0, th)
    A = np.where(small, 1.0 - th**2 / 6, np.sin(ths) / ths)
    B = np.where(small, 0.5 - th**2 / 24, (1 - np.cos(ths)) / ths**2)
    W = skew(w)
    return np.eye(3) + A[:, None, None] * W + B[:, None, None] * (W @ W)


def left_jacobian(w):
    """Batched left Jacobian of SO(3): d exp([w]x) = [J dw]x exp([w]x)."""
    th = np.linalg.norm(w, axis=1)
    small = th < 1e-8
    ths = np.where(small, 1.0, th)
    B = np.where(small, 0.5 - th**2 / 24, (1 - np.cos(ths)) / ths**2)
    Cc = np.where(small, 1.0 / 6 - th**2 / 120, (ths - np.sin(ths)) / ths**3)
    W = skew(w)
    return np.eye(3) + B[:, None, None] * W + Cc[:, None, None] * (W @ W)


def skew(w):
    W = np.zeros(w.shape[:-1] + (3, 3))
    W[..., 0, 1], W[..., 0, 2] = -w[..., 2], w[..., 1]
    W[..., 1, 0], W[..., 1, 2] = w[..., 2], -w[..., 0]
    W[..., 2, 0], W[..., 2, 1] = -w[..., 1], w[..., 0]
    return W


class DinoBA:
    """Residuals (pixels) and analytic sparse Jacobian over the free unknowns.

    Full parameter vector: per camera [w(3), t(3), f, u0, v0] (9 x m), then
    per point X(3).  Camera 1's w and t and camera 2's t_y are held fixed;
    the solver sees only the remaining (free) entries.
    """

    def __init__(self, intr, ts, Rs, X, cam_idx, pt_idx, obs):
        self.m, self.npts, self.nobs = len(ts), len(X), len(obs)
        self.R_init = Rs
        self.cam_idx, self.pt_idx, self.obs = cam_idx, pt_idx, obs
        cams = np.hstack([np.zeros((self.m, 3)), ts, intr])
        self.full0 = np.concatenate([cams.ravel(), X.ravel()])
        fixed = np.zeros(self.full0.size, bool)
        fixed[0:6] = True                  # camera 1: w and t
        fixed[9 + 3 + 1] = True            # camera 2: t_y
        self.free = np.flatnonzero(~fixed)
        colmap = np.full(self.full0.size, -1)
        colmap[self.free] = np.arange(self.free.size)
        self.n_unknowns = self.free.size

        # Jacobian structure: 11 entries per residual row, columns ascending
        # (x row: w, t, f, u0, X; y row: w, t, f, v0, X).
        c0 = 9 * cam_idx[:, None]
        p0 = 9 * self.m + 3 * pt_idx[:, None]
        cols_x = np.hstack([c0 + np.arange(7), c0 + 7, p0 + np.arange(3)])
        cols_y = np.hstack([c0 + np.arange(7), c0 + 8, p0 + np.arange(3)])
        cols = np.stack([cols_x, cols_y], axis=1).reshape(2 * self.nobs, 11)
        self.keep = colmap[cols] >= 0
        self.indices = colmap[cols][self.keep]
        self.indptr = np.concatenate([[0], np.cumsum(self.keep.sum(1))])
        self.shape = (2 * self.nobs, self.n_unknowns)

    def x0(self):
        return self.full0[self.free].copy()

    def unpack(self, x):
        full = self.full0.copy()
        full[self.free] = x
        cams = full[:9 * self.m].reshape(self.m, 9)
        return cams, full[9 * self.m:].reshape(self.npts, 3)

    def _project(self, x):
        cams, X = self.unpack(x)
        R = rodrigues(cams[:, :3]) @ self.R_init           # [m, 3, 3]
        Rc, cc = R[self.cam_idx], cams[self.cam_idx]
        d = X[self.pt_idx] - cc[:, 3:6]                    # X - t
        a = np.einsum("nji,nj->ni", Rc, d)                 # R^T (X - t)
        mm = a[:, :2] / a[:, 2:3]
        return cams, Rc, cc, d, a, mm

    def residuals(self, x):
        _, _, cc, _, _, mm = self._project(x)
        pred = cc[:, 6:7] * mm + cc[:, 7:9]
        return (pred - self.obs).ravel()

    def jacobian(self, x):
        cams, Rc, cc, d, a, mm = self._project(x)
        f, n = cc[:, 6], self.nobs
        # b = d(x,y)/da, rows for x and y:  (f/a3)(1,0,-m1), (f/a3)(0,1,-m2)
        b = np.zeros((n, 2, 3))
        s = f / a[:, 2]
        b[:, 0, 0] = s
        b[:, 1, 1] = s
        b[:, :, 2] = -s[:, None] * mm
        Rb = np.einsum("nij,nkj->nki", Rc, b)              # R b, [n, 2, 3]
        # d/dw at w != 0: ((R b) x (X - t)) mapped through the left Jacobian.
        g = np.cross(Rb, d[:, None, :])
        Jl = left_jacobian(cams[:, :3])[self.cam_idx]
        dw = np.einsum("nki,nij->nkj", g, Jl)
        vals = np.empty((n, 2, 11))
        vals[:, :, 0:3] = dw
        vals[:, :, 3:6] = -Rb
        vals[:, :, 6] = mm                                 # d/df
        vals[:, :, 7] = 1.0                                # d/du0, d/dv0
        vals[:, :, 8:11] = Rb                              # d/dX
        data = vals.reshape(2 * n, 11)[self.keep]
        return sp.csr_matrix((data, self.indices, self.indptr),
                             shape=self.shape)

    def sparsity(self):
        return sp.csr_matrix((np.ones(self.indices.size), self.indices,
                              self.indptr), shape=self.shape)

    def e_px(self, r):
        """e = f0 sqrt(E / (2n - unknowns)), E = sum (r/f0)^2."""
        E = np.sum((r / F0) ** 2)
        return F0 * np.sqrt(E / (2 * self.nobs - self.n_unknowns))


# --------------------------------------------------------------------------
# Checks and runs
# --------------------------------------------------------------------------
def check_jacobian(prob, n_cols=80, seed=0):
    """Central differences on random columns (half of them camera columns),
    at x0 (all w = 0) and at a perturbed x0 (w != 0)."""
    rng = np.random.default_rng(seed)
    n_cam = int(np.sum(prob.free < 9 * prob.m))       # free camera unknowns
    picks = np.concatenate([
        rng.choice(n_cam, n_cols // 2, replace=False),
        rng.choice(np.arange(n_cam, prob.n_unknowns), n_cols // 2,
                   replace=False)])
    x1 = prob.x0() * (1 + 1e-3 * rng.standard_normal(prob.n_unknowns))
    is_w = (prob.free < 9 * prob.m) & (prob.free % 9 < 3)
    x1[is_w] = 0.1 * rng.standard_normal(is_w.sum())   # rotations w != 0
    for label, x in (("x0", prob.x0()), ("perturbed x0", x1)):
        J = prob.jacobian(x).tocsc()
        worst = 0.0
        for j in picks:
            h = 1e-6 * max(1.0, abs(x[j]))
            xp, xm = x.copy(), x.copy()
            xp[j] += h
            xm[j] -= h
            fd = (prob.residuals(xp) - prob.residuals(xm)) / (2 * h)
            an = J[:, [j]].toarray().ravel()
            worst = max(worst, np.max(np.abs(fd - an))
                        / max(1.0, np.max(np.abs(fd))))
        print(f"jacobian check at {label}: max rel. difference over "
              f"{n_cols} columns = {worst:.2e}")
        if worst > 1e-5:
            sys.exit("analytic Jacobian disagrees with finite differences")


def peak_rss_mib():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def run(prob, name, **kw):
    x0 = prob.x0()
    e0 = prob.e_px(prob.residuals(x0))
    t0 = time.perf_counter()
    res = least_squares(prob.residuals, x0, method="trf", x_scale="jac", **kw)
    seconds = time.perf_counter() - t0
    return {
        "name": name,
        "initial_e_px": float(e0),
        "final_e_px": float(prob.e_px(res.fun)),
        "final_cost_px2": float(0.5 * res.fun @ res.fun),
        "nfev": int(res.nfev),
        "njev": int(res.njev) if res.njev is not None else None,
        "seconds": seconds,
        "status": int(res.status),
        "message": res.message,
        "peak_rss_mib": peak_rss_mib(),
        "jacobian": "analytic" if callable(kw["jac"]) else kw["jac"],
        "options": dict({"method": "trf", "x_scale": "jac"},
                        **{k: v for k, v in kw.items()
                           if k not in ("jac", "jac_sparsity")}),
    }


def print_table(c):
    print(f"\n== {c['name']} ==  ({c['message']})")
    for key, fmt in (("initial e (px)", f"{c['initial_e_px']:.6f}"),
                     ("final e (px)", f"{c['final_e_px']:.6f}"),
                     ("final cost 0.5*sum r^2 (px^2)",
                      f"{c['final_cost_px2']:.6f}"),
                     ("nfev", str(c["nfev"])), ("njev", str(c["njev"])),
                     ("solve seconds", f"{c['seconds']:.3f}"),
                     ("peak RSS so far (MiB)", f"{c['peak_rss_mib']:.1f}")):
        print(f"  {key:<32} {fmt}")


def main(args):
    Ps, cam_idx, pt_idx, obs = load_problem(args.tracks, args.projections)
    prob = DinoBA(*initial_state(Ps, cam_idx, pt_idx, obs),
                  cam_idx, pt_idx, obs)
    e0 = prob.e_px(prob.residuals(prob.x0()))
    print(f"numpy {np.__version__}, scipy {scipy.__version__}, "
          f"threads {args.threads}")
    print(f"cameras {prob.m}, points {prob.npts}, observations {prob.nobs}, "
          f"unknowns {prob.n_unknowns}")
    print(f"initial e = {e0:.12f} px (reference {REFERENCE_INITIAL_E})")
    if abs(e0 - REFERENCE_INITIAL_E) > 5e-7:
        sys.exit("initial e does not match the reference: set-up differs")
    if args.check_jacobian:
        check_jacobian(prob)

    jac = prob.jacobian
    configs = [
        run(prob, "cookbook", jac=jac, ftol=1e-4, tr_solver="lsmr"),
        run(prob, "tight", jac=jac, ftol=1e-10, xtol=1e-10, gtol=1e-10,
            max_nfev=300, tr_solver="lsmr"),
    ]
    if args.with_inner_tight:
        configs.append(run(prob, "tight-inner", jac=jac, ftol=1e-10,
                           xtol=1e-10, gtol=1e-10, max_nfev=100,
                           tr_solver="lsmr",
                           tr_options={"atol": 1e-8, "btol": 1e-8}))
    if args.with_fd:
        configs.append(run(prob, "cookbook-fd", jac="2-point",
                           jac_sparsity=prob.sparsity(), ftol=1e-4))
    for c in configs:
        print_table(c)

    if args.json is not None:
        out = {"solver": "scipy.least_squares", "threads": args.threads,
               "numpy": np.__version__, "scipy": scipy.__version__,
               "num_unknowns": prob.n_unknowns,
               "num_observations": prob.nobs,
               "peak_rss_mib": peak_rss_mib(), "configs": configs}
        args.json.write_text(json.dumps(out, indent=1) + "\n")
        print(f"\nwrote {args.json}")


if __name__ == "__main__":
    main(ARGS)
