//! How sure the solution is: the covariance of the cameras' and points'
//! parameters at the solution (docs/method.md §10).
//!
//! With J the Jacobian of the pixel residuals and σ the pixel noise, the
//! covariance of the estimate is σ² H⁻¹, H = JᵀJ (the Gauss–Newton Hessian
//! at the solution, λ = 0). H is singular by the 7 freedoms of the frame
//! (method.md §5), so the covariance exists only in a gauge:
//!
//! * `lieba`: camera 1's pose held, and the centre component of camera 2
//!   that the scale moves most (the paper's gauge, in the frame the result
//!   is written in);
//! * `two-cams-from-world`: COLMAP's: camera 1's pose held, and the
//!   component of camera 2's translation whose index is the axis along
//!   which camera 2 lies farthest from camera 1 in camera 1's axes (for the
//!   paper's camera, whose centre parameters are the centre itself, the
//!   world axis of largest displacement);
//! * `minimum-trace`: no parameter held; the Moore–Penrose inverse H⁺, whose
//!   trace is the least of all gauges (photogrammetry's inner constraints).
//!   With N the 7 similarity generators (H N = 0) and P = I − N(NᵀN)⁻¹Nᵀ,
//!   H⁺ = P G P for any gauge's generalised inverse G, so it is the `lieba`
//!   gauge's covariance with the similarity projected out;
//! * `constants`: the caller's constants (held points or poses) already fix
//!   the frame; H restricted to the free parameters is regular and the
//!   covariance is unique.
//!
//! Everything goes through the Schur complement, never through H⁻¹ whole.
//! With S = A − Σ Wᵀ E⁻¹ W the reduced camera matrix at λ = 0 (in the
//! unknowns when cameras share parameters) and Y_i = E_α⁻¹ W_αi:
//!
//! ```text
//!     Σ_cc′ = S⁻¹[c, c′]
//!     Σ_cα  = −Σ_j S⁻¹[c, c_j] Y_jᵀ
//!     Σ_αβ  = δ_αβ E_α⁻¹ + Σ_i Σ_j Y_αi S⁻¹[c_i, c_j] Y_βjᵀ
//! ```
//!
//! S⁻¹ is formed dense (its size is the camera unknowns'), so the points
//! need only the blocks of camera pairs that see a common point. The scale
//! is σ̂² = e² of Eq. 33 (with its dof), or a σ the caller gives.

use crate::blocks::{for_each_chunk, Chunk, Pattern};
use crate::camera::CameraModel;
use crate::error::{Error, Result};
use crate::gauge::GaugeParams;
use crate::linear::{check_dense_size, CameraBlocks};
use crate::loss::Loss;
use crate::problem::{Problem, Tracks};
use crate::so3;
use faer::Mat;
use linalg::{dot7, mat7, mul7, small_solve, spd_inverse, transpose};
use rayon::prelude::*;
use selected::SelectedInverse;

mod linalg;
mod output;
mod selected;

pub use linalg::symmetric_eigen;
pub use output::{parse_block, sigma_figures, worst_sigma};

/// The gauge a covariance is expressed in (see the module documentation).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum CovarianceGauge {
    /// Camera 1's pose and one centre component of camera 2 held.
    Lieba,
    /// COLMAP's two-camera gauge.
    TwoCamsFromWorld,
    /// The Moore–Penrose inverse: nothing held, the similarity projected out.
    #[default]
    MinimumTrace,
}

impl CovarianceGauge {
    pub const WORDS: [&'static str; 3] = ["lieba", "two-cams-from-world", "minimum-trace"];

    pub fn word(self) -> &'static str {
        match self {
            CovarianceGauge::Lieba => "lieba",
            CovarianceGauge::TwoCamsFromWorld => "two-cams-from-world",
            CovarianceGauge::MinimumTrace => "minimum-trace",
        }
    }

    pub fn parse(word: &str) -> Option<Self> {
        match word {
            "lieba" => Some(CovarianceGauge::Lieba),
            "two-cams-from-world" => Some(CovarianceGauge::TwoCamsFromWorld),
            "minimum-trace" => Some(CovarianceGauge::MinimumTrace),
            _ => None,
        }
    }
}

/// A camera's or a point's parameter block.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Block {
    Camera(usize),
    Point(usize),
}

/// What to compute.
#[derive(Clone, Debug)]
pub struct CovarianceOptions {
    pub gauge: CovarianceGauge,
    /// The pixel noise σ; `None`: σ̂ = e of Eq. 33.
    pub sigma: Option<f64>,
    /// Cross-covariances wanted, as (row block, column block).
    pub cross: Vec<(Block, Block)>,
    /// The loss the solution was found with (its corrected Jacobians).
    pub loss: Loss,
    /// 0: all cores.
    pub threads: usize,
    /// S⁻¹ by Takahashi's selected inverse on the sparse factor (`Some(true)`)
    /// or whole (`Some(false)`); `None`: selected beyond
    /// [`MAX_DENSE_UNKNOWNS`] camera unknowns.
    pub selected_inverse: Option<bool>,
}

impl Default for CovarianceOptions {
    fn default() -> Self {
        CovarianceOptions {
            gauge: CovarianceGauge::default(),
            sigma: None,
            cross: Vec::new(),
            loss: Loss::Trivial,
            threads: 0,
            selected_inverse: None,
        }
    }
}

/// One cross-covariance block, `rows × cols`, row-major.
#[derive(Clone, Debug)]
pub struct CrossCovariance {
    pub a: Block,
    pub b: Block,
    pub rows: usize,
    pub cols: usize,
    pub values: Vec<f64>,
}

/// The covariance at a solution, scaled by σ².
#[derive(Clone, Debug)]
pub struct Covariance {
    /// The gauge it is expressed in: a [`CovarianceGauge`] word, or
    /// `constants` when the caller's constants fix the frame.
    pub gauge: &'static str,
    /// Per camera, the bits of the tangent parameters the gauge holds (their
    /// rows and columns are 0).
    pub gauge_held: Vec<u32>,
    /// Per camera, the bits the caller holds.
    pub held: Vec<u32>,
    /// The σ (px) the covariance is scaled by, and whether it is σ̂ = e.
    pub sigma: f64,
    pub sigma_estimated: bool,
    /// Degrees of freedom of Eq. 33.
    pub dof: i64,
    /// The camera's tangent parameters, in order (rotation in radians as
    /// the so(3) correction of R ← exp([ω]×) R, then the model's).
    pub parameter_names: &'static [&'static str],
    /// Per camera, DIM×DIM row-major.
    pub cameras: Vec<Vec<f64>>,
    /// Per point, 3×3 row-major.
    pub points: Vec<[f64; 9]>,
    /// Per camera, the 3×3 covariance of its optical centre (propagated
    /// from its parameters).
    pub centres: Vec<[f64; 9]>,
    pub cross: Vec<CrossCovariance>,
    /// The largest relative residual of the similarity generators,
    /// ‖J N‖/‖J_p N_p‖, for `minimum-trace` (0 otherwise).
    pub null_space_residual: f64,
    /// The least determined directions of the cameras' joint covariance:
    /// its largest eigenvalues with their eigenvectors' largest components
    /// (camera, parameter, weight). Empty beyond [`MAX_DIRECTIONS_UNKNOWNS`]
    /// camera unknowns.
    pub directions: Vec<Direction>,
    /// Wall-clock seconds of the computation.
    pub seconds: f64,
}

/// One least determined direction ([`Covariance::directions`]).
#[derive(Clone, Debug)]
pub struct Direction {
    /// The variance along it (σ² × eigenvalue), in the mixed units of the
    /// parameters.
    pub variance: f64,
    /// Its largest components: (camera, parameter name, weight of the unit
    /// eigenvector).
    pub components: Vec<(usize, &'static str, f64)>,
}

/// Above this many camera unknowns the directions (an eigendecomposition of
/// the cameras' whole covariance) are not computed.
pub const MAX_DIRECTIONS_UNKNOWNS: usize = 2000;
/// How many directions, and how many components of each, are kept.
const DIRECTIONS: usize = 5;
const COMPONENTS: usize = 6;

/// The covariance of `problem`'s parameters at their current values.
pub fn covariance<C: GaugeParams>(
    problem: &Problem<C>,
    options: &CovarianceOptions,
) -> Result<Covariance> {
    if let Some(s) = options.sigma {
        if !(s > 0.0) || !s.is_finite() {
            return Err(Error::Covariance(format!(
                "sigma must be a positive number of pixels (got {s})"
            )));
        }
    }
    let threads = if options.threads == 0 {
        std::thread::available_parallelism().map_or(1, |n| n.get())
    } else {
        options.threads
    };
    let pool = crate::blocks::thread_pool(threads)?;
    let start = std::time::Instant::now();
    let mut out =
        pool.install(|| Engine::new(problem, options, threads, &pool)?.finish(problem, options))?;
    out.seconds = start.elapsed().as_secs_f64();
    Ok(out)
}

/// The unknowns' S⁻¹, the chunks' blocks at the solution and, for the
/// minimum-trace gauge, the similarity generators N and K = G N.
struct Engine {
    dim: usize,
    /// Per camera parameter, its unknown.
    unknown: Vec<u32>,
    nu: usize,
    chunks: Vec<Chunk>,
    /// σ² S⁻¹ in the unknowns, held rows and columns 0: whole, or on the
    /// sparse factor's pattern.
    inv: Inverse,
    sigma: f64,
    sigma_estimated: bool,
    dof: i64,
    gauge: &'static str,
    gauge_held: Vec<u32>,
    held: Vec<u32>,
    trace: Option<MinimumTrace>,
}

/// Above this many camera unknowns S⁻¹ is not formed whole: Takahashi's
/// selected inverse on the sparse factor gives the entries the covariances
/// read ([`SelectedInverse`]).
pub const MAX_DENSE_UNKNOWNS: usize = 3000;

/// σ² S⁻¹ (see [`Engine::inv`]).
enum Inverse {
    /// Whole, scaled, held rows and columns 0.
    Dense(Mat<f64>),
    /// On the factor's pattern, unscaled; σ² and the held unknowns applied
    /// on reading.
    Selected {
        s: SelectedInverse,
        s2: f64,
        constant: Vec<bool>,
    },
}

impl Inverse {
    /// Entry (i, j), or `None` off the selected inverse's pattern.
    fn at(&self, i: usize, j: usize) -> Option<f64> {
        match self {
            Inverse::Dense(m) => Some(m[(i, j)]),
            Inverse::Selected { s, s2, constant } => {
                if constant[i] || constant[j] {
                    Some(0.0)
                } else {
                    s.get(i, j).map(|v| s2 * v)
                }
            }
        }
    }

    /// The block of rows × cols from solves with the factor (any entry).
    fn block_by_solves(&self, rows: &[u32], cols: &[u32], out: &mut [f64]) {
        let Inverse::Selected { s, s2, constant } = self else {
            for (k, &r) in rows.iter().enumerate() {
                for (l, &c) in cols.iter().enumerate() {
                    out[k * cols.len() + l] = self.at(r as usize, c as usize).unwrap_or(0.0);
                }
            }
            return;
        };
        let n = constant.len();
        let mut x = Mat::<f64>::zeros(n, cols.len());
        for (l, &c) in cols.iter().enumerate() {
            if !constant[c as usize] {
                x[(c as usize, l)] = 1.0;
            }
        }
        s.solve(&mut x);
        for (k, &r) in rows.iter().enumerate() {
            for l in 0..cols.len() {
                let held = constant[r as usize] || constant[cols[l] as usize];
                out[k * cols.len() + l] = if held { 0.0 } else { s2 * x[(r as usize, l)] };
            }
        }
    }

    /// σ² S⁻¹ r for 7 right-hand sides, held rows 0.
    fn apply7(&self, r: &[[f64; 7]]) -> Vec<[f64; 7]> {
        match self {
            Inverse::Dense(m) => {
                let n = r.len();
                (0..n)
                    .into_par_iter()
                    .map(|i| {
                        let mut v = [0.0; 7];
                        for (j, rj) in r.iter().enumerate() {
                            let s = m[(i, j)];
                            if s != 0.0 {
                                for g in 0..7 {
                                    v[g] += s * rj[g];
                                }
                            }
                        }
                        v
                    })
                    .collect()
            }
            Inverse::Selected { s, s2, constant } => {
                let n = r.len();
                let mut x = Mat::<f64>::zeros(n, 7);
                for (i, ri) in r.iter().enumerate() {
                    if !constant[i] {
                        for g in 0..7 {
                            x[(i, g)] = ri[g];
                        }
                    }
                }
                s.solve(&mut x);
                (0..n)
                    .map(|i| {
                        if constant[i] {
                            [0.0; 7]
                        } else {
                            std::array::from_fn(|g| s2 * x[(i, g)])
                        }
                    })
                    .collect()
            }
        }
    }
}

/// P G P = G − N M Kᵀ − K M Nᵀ + N M T M Nᵀ with M = (NᵀN)⁻¹, T = NᵀK.
struct MinimumTrace {
    /// N and K rows: per unknown and per point coordinate, 7 each.
    n_u: Vec<[f64; 7]>,
    n_p: Vec<[f64; 7]>,
    k_u: Vec<[f64; 7]>,
    k_p: Vec<[f64; 7]>,
    m: [[f64; 7]; 7],
    mtm: [[f64; 7]; 7],
    residual: f64,
}

/// What [`Engine::new`] hands [`Engine::assemble`]: the blocks at the
/// solution and which parameters are held.
struct Setup {
    names: &'static [&'static str],
    dim: usize,
    chunks: Vec<Chunk>,
    pattern: Pattern,
    held: Vec<u32>,
    gauge_held: Vec<u32>,
    fixed: Vec<u32>,
    unknown: Vec<u32>,
    nu: usize,
    gauge: &'static str,
    frame_fixed: bool,
    num_observations: usize,
    free: usize,
}

impl Engine {
    fn new<C: GaugeParams>(
        problem: &Problem<C>,
        options: &CovarianceOptions,
        threads: usize,
        pool: &rayon::ThreadPool,
    ) -> Result<Self> {
        let (nc, dim) = (problem.num_cameras(), C::DIM);
        let all = (1u32 << dim) - 1;
        let mut held = problem.fixed.clone();
        let mut seen = vec![false; nc];
        for o in &problem.observations {
            seen[o.camera as usize] = true;
        }
        // A camera nobody sees has no information: it is held whole.
        for k in 0..nc {
            if !seen[k] {
                held[k] = all;
            }
        }
        if let Some(layout) = &problem.layout {
            layout.unify(&mut held, dim);
        }
        let pose_bits = (0b111u32 << C::CENTRE) | (0b111 << C::ROTATION);
        let frame_fixed = problem.fixed_points.iter().any(|&f| f)
            || (0..nc).any(|k| seen[k] && problem.fixed[k] & pose_bits != 0);
        let (gauge, mut gauge_held) = if frame_fixed {
            ("constants", vec![0u32; nc])
        } else {
            let g = match options.gauge {
                CovarianceGauge::TwoCamsFromWorld => CovarianceGauge::TwoCamsFromWorld,
                _ => CovarianceGauge::Lieba,
            };
            (options.gauge.word(), gauge_constants(problem, g, &seen)?)
        };
        if let Some(layout) = &problem.layout {
            layout.unify(&mut gauge_held, dim);
        }
        let fixed: Vec<u32> = held.iter().zip(&gauge_held).map(|(a, b)| a | b).collect();

        let (unknown, nu): (Vec<u32>, usize) = match &problem.layout {
            Some(l) => (
                l.unknowns().to_vec(),
                *l.block_starts().last().unwrap() as usize,
            ),
            None => ((0..(nc * dim) as u32).collect(), nc * dim),
        };
        let pattern = Pattern::new(problem);
        let mut chunks = Chunk::split(
            problem,
            &pattern,
            threads.min(problem.num_points()).max(1),
            true,
            None,
        );
        // The blocks at the solution, with the caller's constants only (the
        // gauge's parameters keep their Jacobian columns: the similarity
        // generators need them).
        // A free point seen once has no depth, and its block would be
        // rounding rather than an error.
        crate::preprocess::check_observability(problem, &held)?;
        for_each_chunk(pool, &mut chunks, |c| {
            c.behind = c.evaluate(problem, &held, &options.loss, false).err();
        });
        // The first in point order, whatever the threads' timing.
        if let Some(b) = chunks.iter().find_map(|c| c.behind) {
            return Err(Error::Covariance(format!(
                "point {} is behind camera {} at the solution",
                b.point, b.camera
            )));
        }
        // Non-finite parameters make non-finite residuals or Jacobians:
        // refused by name rather than reported as an undetermined point.
        for ch in &chunks {
            let bad_obs = (0..ch.obs.len()).find(|&lo| {
                let dim2 = 2 * dim;
                !ch.residual[2 * lo..2 * lo + 2]
                    .iter()
                    .all(|v| v.is_finite())
                    || !ch.jc[lo * dim2..(lo + 1) * dim2]
                        .iter()
                        .all(|v| v.is_finite())
                    || !ch.jp[lo * 6..lo * 6 + 6].iter().all(|v| v.is_finite())
            });
            if let Some(lo) = bad_obs {
                let o = &problem.observations[ch.obs.start + lo];
                return Err(Error::Covariance(format!(
                    "the residual of point {} in camera {} or its derivatives are not finite at \
                     the solution: a parameter of that camera or point is not a finite number",
                    o.point, o.camera
                )));
            }
        }
        let bad = std::sync::Mutex::new(None);
        for_each_chunk(pool, &mut chunks, |c| {
            if c.eliminate(problem, &pattern, 0.0, false, true).is_err() {
                *bad.lock().unwrap() = Some(c.points.start);
            }
        });
        if bad.into_inner().unwrap().is_some() {
            let ranges = problem.point_ranges();
            let a = (0..problem.num_points())
                .find(|&a| !problem.fixed_points[a] && point_block_singular(&chunks, a))
                .unwrap_or(0);
            return Err(Error::Covariance(format!(
                "point {a} is not determined: its {} observations do not fix its position \
                 (rays parallel or too few)",
                ranges[a + 1] - ranges[a]
            )));
        }
        let free = 3 * problem.num_free_points() + problem.num_free_camera_params(&held);
        let setup = Setup {
            names: C::PARAM_NAMES,
            dim,
            chunks,
            pattern,
            held,
            gauge_held,
            fixed,
            unknown,
            nu,
            gauge,
            frame_fixed,
            num_observations: problem.num_observations(),
            free,
        };
        Engine::assemble(problem.tracks(), setup, options, threads)
    }

    /// The rest of [`Engine::new`], without the camera model: σ̂, S in the
    /// unknowns and its inverse, and the minimum-trace gauge's generators.
    fn assemble(
        problem: Tracks,
        setup: Setup,
        options: &CovarianceOptions,
        threads: usize,
    ) -> Result<Self> {
        let Setup {
            names,
            dim,
            chunks,
            pattern,
            held,
            gauge_held,
            fixed,
            unknown,
            nu,
            gauge,
            frame_fixed,
            num_observations: n_obs,
            free,
        } = setup;
        let nc = problem.num_cameras;
        let cost: f64 = chunks.iter().map(|c| c.cost).sum();
        let freedoms = if frame_fixed { 0 } else { 7.min(free) };
        let dof = 2 * n_obs as i64 - (free - freedoms) as i64;
        let (sigma, sigma_estimated) = match options.sigma {
            Some(s) => (s, false),
            None if dof > 0 => ((2.0 * cost / dof as f64).sqrt(), true),
            None => {
                return Err(Error::Covariance(format!(
                    "no σ̂: the problem has {dof} degrees of freedom (2n − unknowns ≤ 0), so e \
                     of Eq. 33 does not estimate the noise; give the pixel noise σ"
                )))
            }
        };
        if !(sigma > 0.0) || !sigma.is_finite() {
            return Err(Error::Covariance(format!(
                "σ̂ = {sigma} px: the residuals are zero or not finite; give the pixel noise σ"
            )));
        }

        // S in the unknowns (full storage), the held unknowns' rows and
        // columns those of the identity.
        let mut g = vec![0.0; dim * dim * nc];
        let mut gd = vec![0.0; dim * nc];
        let gc = vec![0.0; dim * nc];
        for ch in &chunks {
            for (a, b) in g.iter_mut().zip(&ch.g) {
                *a += b;
            }
            for (a, b) in gd.iter_mut().zip(&ch.g_diag_gn) {
                *a += b;
            }
        }
        let blocks = CameraBlocks {
            dim,
            g: &g,
            g_diag_gn: &gd,
            gc: &gc,
            lambda: 0.0,
            fixed: &fixed,
            chunks: &chunks,
        };
        let is_held = |c: usize, k: usize| fixed[c] & (1 << k) != 0;
        let mut constant = vec![false; nu];
        for c in 0..nc {
            for k in 0..dim {
                if is_held(c, k) {
                    constant[unknown[c * dim + k] as usize] = true;
                }
            }
        }
        // The lower triangle of S in the unknowns, as (row, column, value):
        // the held unknowns' rows and columns those of the identity.
        let mut lower: Vec<(usize, usize, f64)> = Vec::new();
        let u = |c: usize, k: usize| unknown[c * dim + k] as usize;
        let mut push = |x: usize, y: usize, v: f64| lower.push((x.max(y), x.min(y), v));
        for c in 0..nc {
            for k in 0..dim {
                for l in 0..=k {
                    if is_held(c, k) || is_held(c, l) {
                        continue;
                    }
                    push(u(c, k), u(c, l), blocks.diagonal(c, k, l));
                }
            }
        }
        for (p, &(a, b)) in pattern.pairs.iter().enumerate() {
            let (a, b) = (a as usize, b as usize);
            for k in 0..dim {
                for l in 0..dim {
                    if is_held(a, k) || is_held(b, l) {
                        continue;
                    }
                    let v = blocks.pair(p, a, b, k, l);
                    push(u(a, k), u(b, l), v);
                    // Both copies of one shared unknown: the element and its
                    // mirror are both on the diagonal.
                    if u(a, k) == u(b, l) {
                        push(u(a, k), u(b, l), v);
                    }
                }
            }
        }
        for (i, &h) in constant.iter().enumerate() {
            if h {
                push(i, i, 1.0);
            }
        }
        let undetermined = |index: usize| {
            let (c, k) = (0..nc * dim)
                .find(|&i| unknown[i] as usize == index)
                .map(|i| (i / dim, i % dim))
                .unwrap_or((0, 0));
            Error::Covariance(format!(
                "the parameters are not determined in gauge {gauge}: camera {c}'s {} (and those \
                 it trades off with) can change without changing any residual; a camera that \
                 sees too few points, or parameters that need holding",
                names[k]
            ))
        };
        let s2 = sigma * sigma;
        let selected = options.selected_inverse.unwrap_or(nu > MAX_DENSE_UNKNOWNS);
        let inv = if selected {
            Inverse::Selected {
                s: SelectedInverse::new(nu, lower).map_err(undetermined)?,
                s2,
                constant: constant.clone(),
            }
        } else {
            check_dense_size(nc, nu)?;
            let mut s = Mat::<f64>::zeros(nu, nu);
            for &(r, c, v) in &lower {
                s[(r, c)] += v;
                if r != c {
                    s[(c, r)] += v;
                }
            }
            let mut inv = spd_inverse(s, threads).map_err(undetermined)?;
            for j in 0..nu {
                for i in 0..nu {
                    inv[(i, j)] = if constant[i] || constant[j] {
                        0.0
                    } else {
                        s2 * inv[(i, j)]
                    };
                }
            }
            Inverse::Dense(inv)
        };
        let mut engine = Engine {
            dim,
            unknown,
            nu,
            chunks,
            inv,
            sigma,
            sigma_estimated,
            dof,
            gauge,
            gauge_held,
            held,
            trace: None,
        };
        if gauge == "minimum-trace" {
            engine.trace = Some(engine.minimum_trace(problem)?);
        }
        Ok(engine)
    }

    /// σ² S⁻¹ block of cameras (c, c′), DIM×DIM.
    fn camera_camera(&self, c: usize, d: usize, out: &mut [f64]) {
        let dim = self.dim;
        let rows = &self.unknown[c * dim..(c + 1) * dim];
        let cols = &self.unknown[d * dim..(d + 1) * dim];
        for k in 0..dim {
            for l in 0..dim {
                match self.inv.at(rows[k] as usize, cols[l] as usize) {
                    Some(v) => out[k * dim + l] = v,
                    None => {
                        // Two cameras that see no point together: off the
                        // factor's pattern, from solves.
                        self.inv.block_by_solves(rows, cols, out);
                        return;
                    }
                }
            }
        }
    }

    /// Point α's views: (camera, Y = E⁻¹ W, 3×DIM) and E⁻¹.
    fn loadings(&self, problem: Tracks, a: usize) -> (Vec<(usize, Vec<f64>)>, [f64; 9]) {
        let dim = self.dim;
        let ch = self
            .chunks
            .iter()
            .find(|c| c.points.contains(&a))
            .expect("every point is in a chunk");
        let la = a - ch.points.start;
        let inv: [f64; 9] = ch.e_inv[la * 9..la * 9 + 9].try_into().unwrap();
        let ranges = problem.point_ranges();
        let mut out = Vec::with_capacity(ranges[a + 1] - ranges[a]);
        for oi in ranges[a]..ranges[a + 1] {
            let cam = problem.observations[oi].camera as usize;
            let lo = oi - ch.obs.start;
            let w = &ch.w_block_here(lo, dim)[..3 * dim];
            let mut y = vec![0.0; 3 * dim];
            for r in 0..3 {
                for k in 0..dim {
                    y[r * dim + k] = inv[r * 3] * w[k]
                        + inv[r * 3 + 1] * w[dim + k]
                        + inv[r * 3 + 2] * w[2 * dim + k];
                }
            }
            out.push((cam, y));
        }
        (out, inv)
    }

    /// The gauge's covariance of blocks (a, b), rows(a) × rows(b), before
    /// the minimum-trace projection.
    fn gauge_block(&self, problem: Tracks, a: Block, b: Block) -> Vec<f64> {
        let dim = self.dim;
        let s2 = self.sigma * self.sigma;
        let mut sc = vec![0.0; dim * dim];
        match (a, b) {
            (Block::Camera(c), Block::Camera(d)) => {
                let mut out = vec![0.0; dim * dim];
                self.camera_camera(c, d, &mut out);
                out
            }
            (Block::Camera(c), Block::Point(p)) => {
                // −Σ_j Σ[c, c_j] Y_jᵀ
                let (views, _) = self.loadings(problem, p);
                let mut out = vec![0.0; dim * 3];
                for (cj, y) in &views {
                    self.camera_camera(c, *cj, &mut sc);
                    for k in 0..dim {
                        for r in 0..3 {
                            let v: f64 = (0..dim).map(|l| sc[k * dim + l] * y[r * dim + l]).sum();
                            out[k * 3 + r] -= v;
                        }
                    }
                }
                out
            }
            (Block::Point(_), Block::Camera(_)) => {
                let t = self.gauge_block(problem, b, a);
                transpose(&t, dim, 3)
            }
            (Block::Point(p), Block::Point(q)) => {
                let (vp, einv) = self.loadings(problem, p);
                let vq = if p == q {
                    vp.clone()
                } else {
                    self.loadings(problem, q).0
                };
                let mut out = [0.0; 9];
                if p == q && !problem.fixed_points[p] {
                    for i in 0..9 {
                        out[i] = s2 * einv[i];
                    }
                }
                // Z_i = Σ_j Σ[c_i, c_j] Y_jᵀ (DIM×3), then Σ_i Y_i Z_i.
                let mut z = vec![0.0; dim * 3];
                for (ci, yi) in &vp {
                    z.fill(0.0);
                    for (cj, yj) in &vq {
                        self.camera_camera(*ci, *cj, &mut sc);
                        for k in 0..dim {
                            for r in 0..3 {
                                z[k * 3 + r] += (0..dim)
                                    .map(|l| sc[k * dim + l] * yj[r * dim + l])
                                    .sum::<f64>();
                            }
                        }
                    }
                    for r in 0..3 {
                        for s in 0..3 {
                            out[r * 3 + s] += (0..dim)
                                .map(|k| yi[r * dim + k] * z[k * 3 + s])
                                .sum::<f64>();
                        }
                    }
                }
                out.to_vec()
            }
        }
    }

    /// A point's own block in the gauge, E⁻¹σ² + Σ_i Σ_j Y_i Σ[c_i, c_j] Y_jᵀ,
    /// each unordered pair of views once (the block is symmetric).
    fn point_diagonal(&self, problem: Tracks, a: usize) -> [f64; 9] {
        let dim = self.dim;
        let s2 = self.sigma * self.sigma;
        let (views, einv) = self.loadings(problem, a);
        let mut out = [0.0; 9];
        if !problem.fixed_points[a] {
            for i in 0..9 {
                out[i] = s2 * einv[i];
            }
        }
        let mut t = vec![0.0; 3 * dim];
        let mut sc = vec![0.0; dim * dim];
        for (i, (ci, yi)) in views.iter().enumerate() {
            for (cj, yj) in &views[i..] {
                // t = Y_i Σ[c_i, c_j] (3×D), column by column of Σ.
                self.camera_camera(*ci, *cj, &mut sc);
                for l in 0..dim {
                    for r in 0..3 {
                        let y = &yi[r * dim..(r + 1) * dim];
                        t[r * dim + l] = (0..dim).map(|k| y[k] * sc[k * dim + l]).sum();
                    }
                }
                let same = std::ptr::eq(ci, cj) && std::ptr::eq(yi, yj);
                for r in 0..3 {
                    for q in 0..3 {
                        let v: f64 = (0..dim).map(|l| t[r * dim + l] * yj[q * dim + l]).sum();
                        if same {
                            out[r * 3 + q] += v;
                        } else {
                            out[r * 3 + q] += v;
                            out[q * 3 + r] += v;
                        }
                    }
                }
            }
        }
        out
    }

    /// The rows of N (or K) of a block.
    fn rows(&self, rows_u: &[[f64; 7]], rows_p: &[[f64; 7]], b: Block) -> Vec<[f64; 7]> {
        match b {
            Block::Camera(c) => (0..self.dim)
                .map(|k| rows_u[self.unknown[c * self.dim + k] as usize])
                .collect(),
            Block::Point(p) => rows_p[p * 3..p * 3 + 3].to_vec(),
        }
    }

    /// The covariance of blocks (a, b) in the requested gauge.
    fn block(&self, problem: Tracks, a: Block, b: Block) -> Vec<f64> {
        let mut out = match (a, b) {
            (Block::Point(p), Block::Point(q)) if p == q => {
                self.point_diagonal(problem, p).to_vec()
            }
            _ => self.gauge_block(problem, a, b),
        };
        if let Some(t) = &self.trace {
            let (na, ka) = (self.rows(&t.n_u, &t.n_p, a), self.rows(&t.k_u, &t.k_p, a));
            let (nb, kb) = (self.rows(&t.n_u, &t.n_p, b), self.rows(&t.k_u, &t.k_p, b));
            let cols = nb.len();
            for (i, (ni, ki)) in na.iter().zip(&ka).enumerate() {
                let nm = mul7(ni, &t.m);
                let km = mul7(ki, &t.m);
                let nmtm = mul7(ni, &t.mtm);
                for j in 0..cols {
                    out[i * cols + j] +=
                        -dot7(&nm, &kb[j]) - dot7(&km, &nb[j]) + dot7(&nmtm, &nb[j]);
                }
            }
        }
        out
    }

    /// The cameras' joint covariance in the requested gauge (nu × nu), its
    /// largest eigenvalues and their eigenvectors' largest components.
    fn directions(&self, names: &'static [&'static str]) -> Vec<Direction> {
        let nu = self.nu;
        if nu > MAX_DIRECTIONS_UNKNOWNS || nu == 0 {
            return Vec::new();
        }
        let Inverse::Dense(m) = &self.inv else {
            return Vec::new();
        };
        let mut m = m.clone();
        if let Some(t) = &self.trace {
            for i in 0..nu {
                let nm = mul7(&t.n_u[i], &t.m);
                let km = mul7(&t.k_u[i], &t.m);
                let nmtm = mul7(&t.n_u[i], &t.mtm);
                for j in 0..nu {
                    m[(i, j)] +=
                        -dot7(&nm, &t.k_u[j]) - dot7(&km, &t.n_u[j]) + dot7(&nmtm, &t.n_u[j]);
                }
            }
        }
        let Ok(evd) = m.self_adjoint_eigen(faer::Side::Lower) else {
            return Vec::new();
        };
        let (s, u) = (evd.S(), evd.U());
        // Per unknown, a camera and parameter that has it.
        let mut name = vec![(0usize, ""); nu];
        for (i, &x) in self.unknown.iter().enumerate().rev() {
            name[x as usize] = (i / self.dim, names[i % self.dim]);
        }
        (0..DIRECTIONS.min(nu))
            .map(|r| {
                let e = nu - 1 - r;
                let mut comps: Vec<(usize, &'static str, f64)> =
                    (0..nu).map(|i| (name[i].0, name[i].1, u[(i, e)])).collect();
                comps.sort_by(|a, b| b.2.abs().total_cmp(&a.2.abs()));
                comps.truncate(COMPONENTS);
                Direction {
                    variance: s[e],
                    components: comps,
                }
            })
            .filter(|d| d.variance > 0.0)
            .collect()
    }

    /// Calls `f(point, camera, J_c, J_p)` for every observation (J_c 2×D,
    /// J_p 2×3, row-major).
    fn each_view(&self, problem: Tracks, mut f: impl FnMut(usize, usize, &[f64], &[f64])) {
        let dim = self.dim;
        let ranges = problem.point_ranges();
        for ch in &self.chunks {
            for a in ch.points.clone() {
                for oi in ranges[a]..ranges[a + 1] {
                    let lo = oi - ch.obs.start;
                    f(
                        a,
                        problem.observations[oi].camera as usize,
                        &ch.jc[lo * 2 * dim..(lo + 1) * 2 * dim],
                        &ch.jp[lo * 6..lo * 6 + 6],
                    );
                }
            }
        }
    }

    /// N (the similarity generators in the parameters) and K = G N.
    fn minimum_trace(&self, problem: Tracks) -> Result<MinimumTrace> {
        let (dim, nc, np) = (self.dim, problem.num_cameras(), problem.num_points());
        // Generators about the points' centroid: translation along x, y,
        // z, rotation about x, y, z, scale.
        let mut centroid = [0.0; 3];
        for x in problem.points {
            for i in 0..3 {
                centroid[i] += x[i] / np as f64;
            }
        }
        let mut n_p = vec![[0.0; 7]; 3 * np];
        for (a, x) in problem.points.iter().enumerate() {
            let d = [x[0] - centroid[0], x[1] - centroid[1], x[2] - centroid[2]];
            for i in 0..3 {
                n_p[a * 3 + i][i] = 1.0;
                n_p[a * 3 + i][6] = d[i];
            }
            for k in 0..3 {
                let mut e = [0.0; 3];
                e[k] = 1.0;
                let r = so3::cross(&e, &d);
                for i in 0..3 {
                    n_p[a * 3 + i][3 + k] = r[i];
                }
            }
        }
        // Camera rows: the camera motion that keeps every residual of the
        // camera unchanged under the point motion, J_c δc = −J_p δX, in the
        // least-squares sense over its observations (exact for a similarity).
        let mut rhs = vec![[0.0; 7]; nc * dim];
        let ranges = problem.point_ranges();
        self.each_view(problem, |a, cam, jc, jp| {
            for g in 0..7 {
                let v: [f64; 2] = [
                    (0..3).map(|i| jp[i] * n_p[a * 3 + i][g]).sum(),
                    (0..3).map(|i| jp[3 + i] * n_p[a * 3 + i][g]).sum(),
                ];
                for k in 0..dim {
                    rhs[cam * dim + k][g] -= jc[k] * v[0] + jc[dim + k] * v[1];
                }
            }
        });
        let mut g = vec![0.0; dim * dim * nc];
        for ch in &self.chunks {
            for (a, b) in g.iter_mut().zip(&ch.g) {
                *a += b;
            }
        }
        let mut n_cam = vec![[0.0; 7]; nc * dim];
        for c in 0..nc {
            let free: Vec<usize> = (0..dim).filter(|&k| self.held[c] & (1 << k) == 0).collect();
            if free.is_empty() {
                continue;
            }
            let f = free.len();
            let mut m = vec![0.0; f * f];
            for (i, &k) in free.iter().enumerate() {
                for (j, &l) in free.iter().enumerate() {
                    let (hi, lo) = (k.max(l), k.min(l));
                    m[i * f + j] = g[c * dim * dim + hi * dim + lo];
                }
            }
            for gen in 0..7 {
                let b: Vec<f64> = free.iter().map(|&k| rhs[c * dim + k][gen]).collect();
                let x = small_solve(&m, &b, f).ok_or_else(|| {
                    Error::Covariance(format!(
                        "camera {c}'s parameters are not determined by its observations \
                         (its Gauss–Newton block is singular); the minimum-trace gauge needs \
                         each camera determined given the points"
                    ))
                })?;
                for (i, &k) in free.iter().enumerate() {
                    n_cam[c * dim + k][gen] = x[i];
                }
            }
        }
        // How exactly is J N = 0?
        let mut worst = 0.0f64;
        self.each_view(problem, |a, cam, jc, jp| {
            for gen in 0..7 {
                for r in 0..2 {
                    let p: f64 = (0..3).map(|i| jp[r * 3 + i] * n_p[a * 3 + i][gen]).sum();
                    let q: f64 = (0..dim)
                        .map(|k| jc[r * dim + k] * n_cam[cam * dim + k][gen])
                        .sum();
                    let scale = (0..3).map(|i| jp[r * 3 + i].abs()).sum::<f64>()
                        * (0..3).map(|i| n_p[a * 3 + i][gen].abs()).sum::<f64>();
                    if scale > 0.0 {
                        worst = worst.max((p + q).abs() / scale);
                    }
                }
            }
        });
        if !(worst < 1e-6) {
            return Err(Error::Covariance(format!(
                "the similarity transformations are not a null space of this problem's \
                 Jacobian (relative residual {worst:.1e}); use gauge lieba or \
                 two-cams-from-world"
            )));
        }
        let mut n_u = vec![[0.0; 7]; self.nu];
        let mut set = vec![false; self.nu];
        for (i, &u) in self.unknown.iter().enumerate() {
            if !set[u as usize] {
                n_u[u as usize] = n_cam[i];
                set[u as usize] = true;
            }
        }
        // K = G N by the Schur complement: r = n_u − Pᵀ Σ Wᵀ E⁻¹ n_α,
        // x_u = S⁻¹ r, x_α = E⁻¹ (n_α − Σ W x_c). `inv` holds σ² S⁻¹: G
        // here is unscaled, so divide.
        let s2 = self.sigma * self.sigma;
        let mut r = n_u.clone();
        for ch in &self.chunks {
            for a in ch.points.clone() {
                let la = a - ch.points.start;
                let inv = &ch.e_inv[la * 9..la * 9 + 9];
                let y: Vec<[f64; 7]> = (0..3)
                    .map(|i| {
                        let mut v = [0.0; 7];
                        for (gen, vg) in v.iter_mut().enumerate() {
                            *vg = (0..3).map(|j| inv[i * 3 + j] * n_p[a * 3 + j][gen]).sum();
                        }
                        v
                    })
                    .collect();
                for oi in ranges[a]..ranges[a + 1] {
                    let cam = problem.observations[oi].camera as usize;
                    let lo = oi - ch.obs.start;
                    let w = &ch.w_block_here(lo, dim)[..3 * dim];
                    for k in 0..dim {
                        let u = self.unknown[cam * dim + k] as usize;
                        for gen in 0..7 {
                            r[u][gen] -= (0..3).map(|i| w[i * dim + k] * y[i][gen]).sum::<f64>();
                        }
                    }
                }
            }
        }
        let k_u: Vec<[f64; 7]> = self
            .inv
            .apply7(&r)
            .iter()
            .map(|v| v.map(|x| x / s2))
            .collect();
        let mut k_p = vec![[0.0; 7]; 3 * np];
        for ch in &self.chunks {
            for a in ch.points.clone() {
                let la = a - ch.points.start;
                let inv = &ch.e_inv[la * 9..la * 9 + 9];
                let mut t = [[0.0; 7]; 3];
                for i in 0..3 {
                    t[i] = n_p[a * 3 + i];
                }
                for oi in ranges[a]..ranges[a + 1] {
                    let cam = problem.observations[oi].camera as usize;
                    let lo = oi - ch.obs.start;
                    let w = &ch.w_block_here(lo, dim)[..3 * dim];
                    for i in 0..3 {
                        for k in 0..dim {
                            let xu = &k_u[self.unknown[cam * dim + k] as usize];
                            for gen in 0..7 {
                                t[i][gen] -= w[i * dim + k] * xu[gen];
                            }
                        }
                    }
                }
                for i in 0..3 {
                    for gen in 0..7 {
                        k_p[a * 3 + i][gen] = (0..3).map(|j| inv[i * 3 + j] * t[j][gen]).sum();
                    }
                }
            }
        }
        // K = G N with G = σ² × the unscaled inverse: scale K.
        let k_u: Vec<[f64; 7]> = k_u.iter().map(|v| v.map(|x| x * s2)).collect();
        let k_p: Vec<[f64; 7]> = k_p.iter().map(|v| v.map(|x| x * s2)).collect();
        let mut ntn = [[0.0; 7]; 7];
        let mut ntk = [[0.0; 7]; 7];
        for (n, k) in n_u.iter().zip(&k_u).chain(n_p.iter().zip(&k_p)) {
            for i in 0..7 {
                for j in 0..7 {
                    ntn[i][j] += n[i] * n[j];
                    ntk[i][j] += n[i] * k[j];
                }
            }
        }
        let flat: Vec<f64> = ntn.iter().flatten().copied().collect();
        let mut m = [[0.0; 7]; 7];
        for j in 0..7 {
            let mut e = vec![0.0; 7];
            e[j] = 1.0;
            let x = small_solve(&flat, &e, 7).ok_or_else(|| {
                Error::Covariance(
                    "the similarity generators are degenerate (all points on a line?)".into(),
                )
            })?;
            for i in 0..7 {
                m[i][j] = x[i];
            }
        }
        let mtm = mat7(&mat7(&m, &ntk), &m);
        Ok(MinimumTrace {
            n_u,
            n_p,
            k_u,
            k_p,
            m,
            mtm,
            residual: worst,
        })
    }

    fn finish<C: GaugeParams>(
        self,
        problem: &Problem<C>,
        options: &CovarianceOptions,
    ) -> Result<Covariance> {
        let centre = |c: usize, cov: &[f64]| centre_covariance(&problem.cameras[c], cov);
        self.finish_tracks(problem.tracks(), C::PARAM_NAMES, &centre, options)
    }

    /// [`Engine::finish`] without the camera model: `names` are its
    /// parameters', `centre(c, cov)` camera c's centre's covariance from
    /// its parameters' `cov`.
    fn finish_tracks(
        self,
        problem: Tracks,
        names: &'static [&'static str],
        centre: &(dyn Fn(usize, &[f64]) -> [f64; 9] + Sync),
        options: &CovarianceOptions,
    ) -> Result<Covariance> {
        let (dim, nc, np) = (self.dim, problem.num_cameras(), problem.num_points());
        for &(a, b) in &options.cross {
            for x in [a, b] {
                let ok = match x {
                    Block::Camera(c) => c < nc,
                    Block::Point(p) => p < np,
                };
                if !ok {
                    return Err(Error::Covariance(format!(
                        "cross-covariance of {x:?}: the problem has {nc} cameras and {np} points"
                    )));
                }
            }
        }
        let cameras: Vec<Vec<f64>> = (0..nc)
            .into_par_iter()
            .map(|c| self.block(problem, Block::Camera(c), Block::Camera(c)))
            .collect();
        let points: Vec<[f64; 9]> = (0..np)
            .into_par_iter()
            .map(|a| {
                let v = self.block(problem, Block::Point(a), Block::Point(a));
                v.try_into().unwrap()
            })
            .collect();
        let centres: Vec<[f64; 9]> = (0..nc).map(|c| centre(c, &cameras[c])).collect();
        let cross: Vec<CrossCovariance> = options
            .cross
            .iter()
            .map(|&(a, b)| {
                let size = |x: Block| match x {
                    Block::Camera(_) => dim,
                    Block::Point(_) => 3,
                };
                CrossCovariance {
                    a,
                    b,
                    rows: size(a),
                    cols: size(b),
                    values: self.block(problem, a, b),
                }
            })
            .collect();
        let all_finite = cameras
            .iter()
            .flatten()
            .chain(points.iter().flatten())
            .chain(centres.iter().flatten())
            .chain(cross.iter().flat_map(|x: &CrossCovariance| x.values.iter()))
            .all(|v| v.is_finite());
        if !all_finite {
            return Err(Error::Covariance(
                "the covariance is not finite (the problem is too ill-conditioned in this gauge)"
                    .into(),
            ));
        }
        let directions = self.directions(names);
        // Minimum-trace holds nothing (the lieba gauge it starts from is
        // projected out).
        let gauge_held = if self.trace.is_some() {
            vec![0; nc]
        } else {
            self.gauge_held
        };
        Ok(Covariance {
            gauge: self.gauge,
            gauge_held,
            held: self.held,
            sigma: self.sigma,
            sigma_estimated: self.sigma_estimated,
            dof: self.dof,
            parameter_names: names,
            cameras,
            points,
            centres,
            cross,
            null_space_residual: self.trace.as_ref().map_or(0.0, |t| t.residual),
            directions,
            seconds: 0.0,
        })
    }
}

/// Whether point α's block E_α (from its chunk) is singular.
fn point_block_singular(chunks: &[Chunk], a: usize) -> bool {
    let ch = chunks.iter().find(|c| c.points.contains(&a)).unwrap();
    let la = a - ch.points.start;
    let e: Vec<f64> = ch.e[la * 9..la * 9 + 9].to_vec();
    small_solve(&e, &[1.0, 0.0, 0.0], 3).is_none()
}

/// The parameters a gauge holds (see the module documentation).
fn gauge_constants<C: GaugeParams>(
    problem: &Problem<C>,
    gauge: CovarianceGauge,
    seen: &[bool],
) -> Result<Vec<u32>> {
    let nc = problem.num_cameras();
    let pose_bits = (0b111u32 << C::CENTRE) | (0b111 << C::ROTATION);
    let Some(first) = (0..nc).find(|&k| seen[k]) else {
        return Err(Error::Covariance("no camera has an observation".into()));
    };
    let c1 = &problem.cameras[first];
    let o1 = c1.centre();
    let dist = |k: usize| {
        let o = problem.cameras[k].centre();
        ((o[0] - o1[0]).powi(2) + (o[1] - o1[1]).powi(2) + (o[2] - o1[2]).powi(2)).sqrt()
    };
    let Some(second) =
        (first + 1..nc).find(|&k| seen[k] && dist(k) > 1e-9 * (1.0 + so3::dot(&o1, &o1).sqrt()))
    else {
        return Err(Error::Covariance(
            "the gauge needs two seen cameras with different centres".into(),
        ));
    };
    let largest = |v: &[f64; 3]| {
        (0..3)
            .max_by(|&a, &b| v[a].abs().total_cmp(&v[b].abs()))
            .unwrap_or(0)
    };
    let c2 = &problem.cameras[second];
    let component = match gauge {
        CovarianceGauge::TwoCamsFromWorld if !C::CENTRE_IS_OPTICAL_CENTRE => {
            // COLMAP: camera 2's centre in camera 1's axes, R₁(o₂ − o₁)
            // with R₁ world to camera (`rotation()` is camera to world); the
            // component of that index of camera 2's translation is held.
            let o2 = c2.centre();
            let d = so3::mul_t_vec(
                &c1.rotation(),
                &[o2[0] - o1[0], o2[1] - o1[1], o2[2] - o1[2]],
            );
            largest(&d)
        }
        CovarianceGauge::TwoCamsFromWorld => {
            // The paper's camera has no translation of its own frame to
            // hold a coordinate of: its centre parameters are the centre in
            // the world, and the index COLMAP's rule picks in camera 1's
            // axes would not be the direction that fixes the scale. The
            // component of largest |o₂ − o₁| is.
            let o2 = c2.centre();
            largest(&[o2[0] - o1[0], o2[1] - o1[1], o2[2] - o1[2]])
        }
        _ => {
            // The component the scale about camera 1's centre moves most:
            // X′ = o₁ + (1 + ε)(X − o₁) is in_frame(I, o₁ ε/(1 + ε), 1/(1 + ε)).
            let eps = 1e-6;
            let t = [
                o1[0] * eps / (1.0 + eps),
                o1[1] * eps / (1.0 + eps),
                o1[2] * eps / (1.0 + eps),
            ];
            let moved = c2
                .in_frame(&so3::IDENTITY, &t, 1.0 / (1.0 + eps))
                .gauge_translation();
            let now = c2.gauge_translation();
            largest(&[moved[0] - now[0], moved[1] - now[1], moved[2] - now[2]])
        }
    };
    let mut held = vec![0u32; nc];
    held[first] = pose_bits;
    held[second] |= 1 << (C::CENTRE + component);
    Ok(held)
}

/// The 3×3 covariance of a camera's optical centre, J Σ Jᵀ with J the
/// centre's derivative by its tangent parameters (central differences of
/// the retraction: the centre is linear in the translation and smooth in
/// the rotation, so the error is O(ε²)).
fn centre_covariance<C: CameraModel>(camera: &C, cov: &[f64]) -> [f64; 9] {
    let dim = C::DIM;
    let eps = 1e-6;
    let mut j = vec![0.0; 3 * dim];
    let mut delta = vec![0.0; dim];
    for k in 0..dim {
        delta[k] = eps;
        let plus = camera.retract(&delta).centre();
        delta[k] = -eps;
        let minus = camera.retract(&delta).centre();
        delta[k] = 0.0;
        for i in 0..3 {
            j[i * dim + k] = (plus[i] - minus[i]) / (2.0 * eps);
        }
    }
    let mut out = [0.0; 9];
    for r in 0..3 {
        for s in 0..3 {
            let mut v = 0.0;
            for k in 0..dim {
                for l in 0..dim {
                    v += j[r * dim + k] * cov[k * dim + l] * j[s * dim + l];
                }
            }
            out[r * 3 + s] = v;
        }
    }
    out
}
