//! Storage of the block-sparse normal equations (method.md §6).
//!
//! Only blocks that exist are stored. With J_c (2×D) and J_p (2×3) the
//! Jacobians of one observation's residual ρ (pixels) with respect to its
//! camera and point:
//!
//! ```text
//!     E_α  = Σ_κ J_pᵀ J_p            3×3 per point        (paper's E)
//!     W_ακ = J_pᵀ J_c                3×D per observation  (paper's F, never dense)
//!     G_κ  = Σ_α J_cᵀ J_c            D×D per camera       (paper's G)
//!     g_α  = Σ_κ J_pᵀ ρ,  g_κ = Σ_α J_cᵀ ρ
//! ```
//!
//! plus the camera–camera blocks of the reduced system, one per co-visible
//! pair (κ < λ). The gradient and Gauss–Newton Hessian of method.md §3 are
//! these times 2/f0²; the common factor cancels in every LM step.
//!
//! On large problems W is kept in this product form: J_c and J_p are
//! stored, and W is formed from them where the elimination needs it
//! ([`Chunk::w_stored_or_formed`]); the back substitution, the matrix-free
//! product and the acceleration only multiply by W and Wᵀ, and do so in
//! product form, J_pᵀ(J_c x) and J_cᵀ(J_p v) ([`w_times`]).
//! W is stored itself when it is small enough to stay in cache
//! ([`STORED_W_BYTES`]), with the exact Hessian, whose curvature terms
//! change it, and for the iterative solver, whose matrix-free product reads
//! it twice per CG step.
//!
//! The points are split into as many contiguous chunks as threads. Each
//! [`Chunk`] owns the blocks of its points and observations and its own
//! partial sums of the camera blocks, so chunks run in parallel without
//! sharing, and the partial sums are added in chunk order: the result is
//! the same on every run with the same thread count.

use crate::camera::{CameraModel, MAX_DIM};
use crate::problem::{Problem, Tracks};
use crate::simd::{Fused, MulAdd, Separate};
use rayon::prelude::*;
use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};
use std::ops::Range;
use std::sync::Arc;

/// The parameter blocks that several cameras share (a COLMAP camera's
/// intrinsics, a rig's frame or sensor), for the folded conjugate-gradient
/// solver's block-Jacobi preconditioner: its diagonal block of Pᵀ S P is
///
/// ```text
///     Σ_copies (G_κ + λD_κ) − Σ_α Σ_bᵀ E_α⁻¹ Σ_b,    Σ_b = Σ_κ∈α W_ακ[b]
/// ```
///
/// (the copies' own elimination terms and those of their pairs together are
/// the second sum, with W_ακ[b] the columns of W_ακ that are copies of b). It
/// needs per point only the sum of its views' W columns per shared block.
#[derive(Debug)]
pub(crate) struct SharedPlan {
    /// Per camera parameter (κ·D + k): its shared block, or [`SharedPlan::NONE`].
    pub block: Vec<u32>,
    /// Per camera parameter: its index within the block.
    pub local: Vec<u16>,
    /// Per shared block: its size n_b, the offset of its n_b² matrix in
    /// [`Chunk::s_shared`], of its 3·n_b column sum in the scratch, and its
    /// first unknown.
    pub size: Vec<usize>,
    pub matrix_at: Vec<usize>,
    pub sum_at: Vec<usize>,
    pub first_unknown: Vec<u32>,
}

impl SharedPlan {
    pub const NONE: u32 = u32::MAX;

    /// From the layout: block b's unknowns are `block_start[b]..block_start[b + 1]`,
    /// and a block is shared when more than one camera has a copy of it.
    pub fn new(unknown: &[u32], block_start: &[u32], dim: usize) -> Option<Self> {
        let nb = block_start.len() - 1;
        let block_of = |u: u32| block_start.partition_point(|&s| s <= u) - 1;
        let mut copies = vec![0usize; nb];
        for cam in unknown.chunks(dim) {
            let mut last = usize::MAX;
            for &u in cam {
                let b = block_of(u);
                if b != last {
                    copies[b] += 1;
                    last = b;
                }
            }
        }
        let mut index = vec![Self::NONE; nb];
        let mut plan = SharedPlan {
            block: Vec::with_capacity(unknown.len()),
            local: Vec::with_capacity(unknown.len()),
            size: Vec::new(),
            matrix_at: Vec::new(),
            sum_at: Vec::new(),
            first_unknown: Vec::new(),
        };
        let (mut matrix_at, mut sum_at) = (0, 0);
        for b in 0..nb {
            if copies[b] > 1 {
                let n = (block_start[b + 1] - block_start[b]) as usize;
                index[b] = plan.size.len() as u32;
                plan.size.push(n);
                plan.matrix_at.push(matrix_at);
                plan.sum_at.push(sum_at);
                plan.first_unknown.push(block_start[b]);
                matrix_at += n * n;
                sum_at += 3 * n;
            }
        }
        if plan.size.is_empty() {
            return None;
        }
        for &u in unknown {
            let b = block_of(u);
            plan.block.push(index[b]);
            plan.local.push((u - block_start[b]) as u16);
        }
        plan.matrix_at.push(matrix_at);
        plan.sum_at.push(sum_at);
        Some(plan)
    }

    pub fn num_blocks(&self) -> usize {
        self.size.len()
    }
}

/// A chain through the cameras by visibility, cut into clusters of
/// [`ChainPlan::CLUSTER`] consecutive cameras, for the cluster-tridiagonal
/// preconditioner of the iterative solver (`linear::iterative`; Kushal &
/// Agarwal's, with the clusters along the chain). Each camera is followed
/// by the unvisited camera it shares the most points with (ties to the
/// lower index), or, when it has none, by the lowest unvisited camera: on a
/// sequence or a ring this is the capture order. Elimination sums only the
/// pair blocks within a cluster and between consecutive clusters (the
/// kept pairs): S's block tridiagonal part over the clusters.
#[derive(Debug)]
pub(crate) struct ChainPlan {
    /// The cameras in chain order.
    pub order: Vec<u32>,
    /// Per camera: its position in `order`.
    pub position: Vec<u32>,
    /// Per pattern pair: its slot in [`Chunk::s_chain`], or
    /// [`ChainPlan::NONE`] when the pair is not kept.
    pub slot: Vec<u32>,
    /// Per slot: the cameras of its rows (the earlier in the chain) and
    /// columns.
    pub slot_cameras: Vec<(u32, u32)>,
}

impl ChainPlan {
    pub const NONE: u32 = u32::MAX;
    /// Cameras per cluster: a point seen by up to 9 consecutive cameras of
    /// a sequence couples cameras that are at most one cluster apart.
    pub const CLUSTER: usize = 8;

    pub fn new(pattern: &Pattern, num_cameras: usize) -> Self {
        let mut shared = vec![0u32; pattern.pairs.len()];
        for &p in &pattern.point_pairs {
            shared[p as usize] += 1;
        }
        // Neighbours by shared points, most first (then by index).
        let mut neighbours: Vec<Vec<(u32, u32)>> = vec![Vec::new(); num_cameras];
        for (p, &(a, b)) in pattern.pairs.iter().enumerate() {
            neighbours[a as usize].push((shared[p], b));
            neighbours[b as usize].push((shared[p], a));
        }
        for n in &mut neighbours {
            n.sort_unstable_by(|x, y| y.0.cmp(&x.0).then(x.1.cmp(&y.1)));
        }
        let mut visited = vec![false; num_cameras];
        let mut order = Vec::with_capacity(num_cameras);
        let mut lowest = 0;
        while order.len() < num_cameras {
            while visited[lowest] {
                lowest += 1;
            }
            let mut cur = lowest;
            loop {
                visited[cur] = true;
                order.push(cur as u32);
                match neighbours[cur].iter().find(|&&(_, c)| !visited[c as usize]) {
                    Some(&(_, c)) => cur = c as usize,
                    None => break,
                }
            }
        }
        let mut position = vec![0u32; num_cameras];
        for (s, &c) in order.iter().enumerate() {
            position[c as usize] = s as u32;
        }
        let cluster = |c: u32| position[c as usize] as usize / Self::CLUSTER;
        let mut slot_cameras = Vec::new();
        let slot = pattern
            .pairs
            .iter()
            .map(|&(a, b)| {
                if cluster(a).abs_diff(cluster(b)) > 1 {
                    return Self::NONE;
                }
                let rows_first = position[a as usize] < position[b as usize];
                slot_cameras.push(if rows_first { (a, b) } else { (b, a) });
                (slot_cameras.len() - 1) as u32
            })
            .collect();
        ChainPlan {
            order,
            position,
            slot,
            slot_cameras,
        }
    }

    /// The number of clusters.
    pub fn num_clusters(&self) -> usize {
        self.order.len().div_ceil(Self::CLUSTER)
    }
}

/// A damped block was not positive definite: the trial fails and the
/// damping grows. Which block, and where.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum NotPositiveDefinite {
    /// Point `index`'s damped block E_α + λ D_α.
    Point { index: usize },
    /// The Cholesky factorisation of the reduced camera system, at the
    /// pivot of unknown `index`.
    Pivot { index: usize },
    /// Camera `camera`'s diagonal block of S (the Schur–Jacobi
    /// preconditioner).
    CameraBlock { camera: usize },
    /// Conjugate gradients found pᵀ S p ≤ 0 at step `step`.
    Curvature { step: usize },
}

/// A point went behind a camera that observes it (depth ≤ 0).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct BehindCamera {
    pub point: usize,
    pub camera: usize,
}

/// The smallest damping scale (a diagonal element of JᵀJ) the damping
/// uses: an exact 0 becomes this. Ceres' `min_lm_diagonal` is 1e-6 in px²;
/// lieba's residuals are in units of f0 (600 px), so about 3e-12 here.
pub(crate) const MIN_DAMPING_SCALE: f64 = 1e-12;

/// The co-visibility pattern of the reduced camera system: fixed for a
/// problem, built once.
#[derive(Debug)]
pub(crate) struct Pattern {
    /// Camera pairs (κ, λ), κ < λ, seen together by some point.
    pub pairs: Vec<(u32, u32)>,
    /// For point α, `pair_start[α]..pair_start[α+1]` indexes `point_pairs`,
    /// the pair of every (i, j), i < j, of its observations in row order.
    pub pair_start: Vec<usize>,
    pub point_pairs: Vec<u32>,
    /// The largest number of observations of one point.
    pub max_track: usize,
}

impl Pattern {
    pub fn new<C: CameraModel>(problem: &Problem<C>) -> Self {
        Pattern::of(problem.tracks())
    }

    /// The pattern of `problem`'s tracks.
    pub(crate) fn of(problem: Tracks) -> Self {
        let mut index = PairIndex::new(problem.num_cameras);
        let mut pairs = Vec::new();
        let mut pair_start = Vec::with_capacity(problem.num_points() + 1);
        let mut point_pairs = Vec::new();
        let mut max_track = 0;
        pair_start.push(0);
        for a in 0..problem.num_points() {
            let obs = problem.observations_of(a);
            max_track = max_track.max(obs.len());
            for i in 0..obs.len() {
                for j in i + 1..obs.len() {
                    let key = (obs[i].camera, obs[j].camera);
                    point_pairs.push(index.id(key, &mut pairs));
                }
            }
            pair_start.push(point_pairs.len());
        }
        Pattern {
            pairs,
            pair_start,
            point_pairs,
            max_track,
        }
    }
}

/// The number of each camera pair, in the order pairs are first seen (so
/// the numbering does not depend on how it is looked up). A table of
/// nc × nc slots for up to [`PairIndex::TABLE_CAMERAS`] cameras (4 MB at
/// most, of which only the pages of pairs that occur are touched), a hash
/// map beyond. std's SipHash took 5.5 ms of dubrovnik's set-up (16
/// cameras, 200 000 lookups).
enum PairIndex {
    /// id + 1 of pair (a, b) at a·nc + b; 0 = not seen yet.
    Table {
        nc: usize,
        slots: Vec<u32>,
    },
    Map(HashMap<u64, u32, BuildHasherDefault<PairHasher>>),
}

impl PairIndex {
    const TABLE_CAMERAS: usize = 1024;

    fn new(nc: usize) -> Self {
        if nc <= Self::TABLE_CAMERAS {
            PairIndex::Table {
                nc,
                slots: vec![0; nc * nc],
            }
        } else {
            PairIndex::Map(HashMap::default())
        }
    }

    /// The number of `key`, appended to `pairs` when it is new.
    #[inline]
    fn id(&mut self, key: (u32, u32), pairs: &mut Vec<(u32, u32)>) -> u32 {
        let mut fresh = || {
            pairs.push(key);
            (pairs.len() - 1) as u32
        };
        match self {
            PairIndex::Table { nc, slots } => {
                let slot = &mut slots[key.0 as usize * *nc + key.1 as usize];
                if *slot == 0 {
                    *slot = fresh() + 1;
                }
                *slot - 1
            }
            PairIndex::Map(map) => {
                let packed = (u64::from(key.0) << 32) | u64::from(key.1);
                *map.entry(packed).or_insert_with(fresh)
            }
        }
    }
}

/// A multiplicative hash of one u64 (the packed camera pair): the keys are
/// not chosen by an adversary, and SipHash's resistance costs several
/// times more per lookup.
#[derive(Default)]
struct PairHasher(u64);

impl Hasher for PairHasher {
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.write_u64(u64::from(b));
        }
    }
    fn write_u64(&mut self, x: u64) {
        let h = (self.0 ^ x ^ (x >> 29)).wrapping_mul(0x9E37_79B9_7F4A_7C15);
        self.0 = h ^ (h >> 32);
    }
    fn finish(&self) -> u64 {
        self.0
    }
}

/// What one observation costs a chunk in a trial, in units of the work one
/// camera pair costs the elimination. The evaluation, the back
/// substitution, geodesic acceleration's passes and the candidate's cost
/// run over the observations; only the elimination runs over the pairs.
/// Timing each chunk's share of every parallel stage on ladybug (49
/// cameras, 2 threads) put the ratio between 7 and 13. With the weight of
/// one that the split used before, one of ladybug's two chunks worked 45 %
/// longer than the other, and every stage waited for it (BENCHMARKS.md,
/// "Round 4").
const OBSERVATION_WORK: usize = 10;

/// W (3×D doubles per observation) is stored when all of it fits in this
/// many bytes, and otherwise formed from the stored J_c and J_p where the
/// elimination reads it ([`Chunk::w_stored_or_formed`], 6·D multiply-adds
/// per read; the other kernels multiply in product form, [`w_times`]).
/// Where W stays in
/// cache, reading it is cheaper than forming it: formed, the dinosaur's
/// elimination took 40 % longer (3.5 MB of W) and ladybug (6.9 MB) was no
/// faster. Where it comes from memory, forming it is cheaper: dubrovnik
/// (18 MB) and the 1000-camera ring (259 MB) ran 7–20 % faster per
/// iteration, with 17–39 % less memory (BENCHMARKS.md, rounds 3 and 6).
pub(crate) const STORED_W_BYTES: usize = 8 << 20;

/// Whether the chunks of a problem (or of a shard: each process decides
/// for its own observations) with `observations` observations of
/// D-parameter cameras store W; the iterative solver's (no pair blocks)
/// always do.
pub(crate) fn stores_w(dim: usize, observations: usize, with_pairs: bool) -> bool {
    let bytes = 3 * dim * std::mem::size_of::<f64>() * observations;
    !with_pairs || bytes <= STORED_W_BYTES
}

/// The blocks of one contiguous range of points.
#[derive(Debug)]
pub(crate) struct Chunk {
    pub points: Range<usize>,
    pub obs: Range<usize>,
    // Per observation (indexed from obs.start).
    pub residual: Vec<f64>, // 2
    pub jc: Vec<f64>,       // 2×D
    pub jp: Vec<f64>,       // 6
    /// 3×D per observation, W_ακ, only when the evaluation adds
    /// second-order terms (they change W) or `store_w`; otherwise empty, and
    /// W = J_pᵀJ_c is formed where it is read ([`Chunk::w_stored_or_formed`])
    /// or multiplied in product form ([`w_times`]).
    pub w: Vec<f64>,
    /// Whether W is stored without second-order terms too: for the
    /// matrix-free product of the iterative solver (chunks without
    /// camera-pair blocks), which reads every W twice per CG step, where
    /// forming it each time cost 10–35 % of the iterative solve on
    /// dubrovnik and ladybug; and when W is small ([`STORED_W_BYTES`]).
    pub store_w: bool,
    pub weight: Vec<f64>, // 1: the robust loss's residual scaling
    // Per point (indexed from points.start).
    pub e: Vec<f64>,            // 3×3
    pub e_diag_gn: Vec<f64>,    // 3: diag of J_pᵀJ_p, the damping scale
    pub gp: Vec<f64>,           // 3
    pub e_inv: Vec<f64>,        // 3×3: (E_α + damping)⁻¹ from the last elimination
    pub lambda_point: Vec<f64>, // the damping each point got in the last elimination
    // Partial sums over this chunk's points, per camera or pair.
    pub g: Vec<f64>,         // D×D per camera
    pub g_diag_gn: Vec<f64>, // D per camera
    pub gc: Vec<f64>,        // D per camera
    pub s_diag: Vec<f64>,    // D×D per camera: −Σ Wᵀ E⁻¹ W
    pub s_pairs: Vec<f64>,   // D×D per pair
    pub rhs: Vec<f64>,       // D per camera: Σ Wᵀ E⁻¹ g_α
    /// Per shared block (with a [`SharedPlan`]): −Σ_α Σ_bᵀ E_α⁻¹ Σ_b, n_b×n_b.
    pub s_shared: Vec<f64>,
    pub shared: Option<Arc<SharedPlan>>,
    pub shared_sum: Vec<f64>, // scratch: one point's Σ_b, 3×n_b per shared block
    pub shared_touched: Vec<u32>, // scratch: the shared blocks one point's views have
    /// With a [`ChainPlan`]: −Σ W_aᵀ E⁻¹ W_b per kept pair's slot ((a, b) =
    /// its `slot_cameras`), D×D: the only pair blocks the iterative solver
    /// forms.
    pub s_chain: Vec<f64>,
    pub chain: Option<Arc<ChainPlan>>,
    pub prod: Vec<f64>,    // D per camera: Σ Wᵀ E⁻¹ W v of the last product
    pub y: Vec<f64>,       // scratch: E⁻¹ W of one point's observations (pairs, chain links)
    pub w_point: Vec<f64>, // scratch: W of one point's observations
    pub h_local: Vec<f64>, // scratch: (D+3)² residual Hessian of one observation
    // The step and candidate of this chunk's points.
    pub dp: Vec<f64>,         // 3 per point
    pub x_new: Vec<[f64; 3]>, // per point
    pub touched_cameras: Vec<u32>,
    pub touched_pairs: Vec<u32>,
    /// ½ Σ ρ² over this chunk at the last evaluation (pixels²).
    pub cost: f64,
    /// Results of the last parallel stage, read back in chunk order (kept
    /// here so that the LM loop allocates nothing).
    pub behind: Option<BehindCamera>,
    pub indefinite: bool,
    /// g_pᵀΔp, λ·Δpᵀ D_p Δp and ‖Δp‖² of the last back substitution.
    pub step_dot: (f64, f64, f64),
    // Geodesic acceleration: the second right-hand side and its solution.
    pub gc2: Vec<f64>,  // D per camera: J_cᵀ r_vv
    pub rhs2: Vec<f64>, // D per camera: Σ Wᵀ E⁻¹ J_pᵀ r_vv
    pub gp2: Vec<f64>,  // 3 per point: J_pᵀ r_vv
    pub dp2: Vec<f64>,  // 3 per point
    /// ½ Σ ρ² at the candidate.
    pub candidate_cost: f64,
}

impl Chunk {
    fn new(
        dim: usize,
        points: Range<usize>,
        obs: Range<usize>,
        problem_cameras: usize,
        pattern: &Pattern,
        with_pairs: bool,
        store_w: bool,
        shared: Option<Arc<SharedPlan>>,
        cameras_of_obs: impl Iterator<Item = u32>,
    ) -> Self {
        let (np, no) = (points.len(), obs.len());
        let touched_cameras = ascending_distinct(problem_cameras, cameras_of_obs);
        // The iterative solver never forms camera-pair blocks: no storage.
        let touched_pairs = if with_pairs {
            let range = pattern.pair_start[points.start]..pattern.pair_start[points.end];
            ascending_distinct(
                pattern.pairs.len(),
                pattern.point_pairs[range].iter().copied(),
            )
        } else {
            Vec::new()
        };
        Chunk {
            residual: vec![0.0; 2 * no],
            jc: vec![0.0; 2 * dim * no],
            jp: vec![0.0; 6 * no],
            // Allocated here, among the other per-observation arrays, as
            // before W could be formed: allocated at the first evaluation
            // instead, the dinosaur's elimination ran 20 % slower.
            w: if store_w {
                vec![0.0; 3 * dim * no]
            } else {
                Vec::new()
            },
            store_w,
            w_point: vec![0.0; 3 * dim * pattern.max_track],
            weight: vec![1.0; no],
            e: vec![0.0; 9 * np],
            e_diag_gn: vec![0.0; 3 * np],
            gp: vec![0.0; 3 * np],
            e_inv: vec![0.0; 9 * np],
            lambda_point: vec![0.0; np],
            g: vec![0.0; dim * dim * problem_cameras],
            g_diag_gn: vec![0.0; dim * problem_cameras],
            gc: vec![0.0; dim * problem_cameras],
            s_diag: vec![0.0; dim * dim * problem_cameras],
            s_pairs: vec![
                0.0;
                if with_pairs {
                    dim * dim * pattern.pairs.len()
                } else {
                    0
                }
            ],
            rhs: vec![0.0; dim * problem_cameras],
            s_shared: vec![0.0; shared.as_ref().map_or(0, |p| p.matrix_at[p.num_blocks()])],
            shared_sum: vec![0.0; shared.as_ref().map_or(0, |p| p.sum_at[p.num_blocks()])],
            shared_touched: Vec::new(),
            shared,
            s_chain: Vec::new(),
            chain: None,
            prod: vec![0.0; dim * problem_cameras],
            y: vec![0.0; 3 * dim * pattern.max_track],
            h_local: vec![0.0; (dim + 3) * (dim + 3)],
            dp: vec![0.0; 3 * np],
            x_new: vec![[0.0; 3]; np],
            touched_cameras,
            touched_pairs,
            cost: 0.0,
            behind: None,
            indefinite: false,
            step_dot: (0.0, 0.0, 0.0),
            gc2: vec![0.0; dim * problem_cameras],
            rhs2: vec![0.0; dim * problem_cameras],
            gp2: vec![0.0; 3 * np],
            dp2: vec![0.0; 3 * np],
            candidate_cost: 0.0,
            points,
            obs,
        }
    }

    /// A part with no points: the storage of partial sums over the
    /// cameras and the pairs of `pattern` (a distributed solve's driver adds
    /// the shards' sums into one).
    pub fn sums(dim: usize, num_cameras: usize, pattern: &Pattern, with_pairs: bool) -> Chunk {
        Chunk::new(
            dim,
            0..0,
            0..0,
            num_cameras,
            pattern,
            with_pairs,
            !with_pairs,
            None,
            std::iter::empty(),
        )
    }

    /// Splits the problem's points into `n` contiguous chunks of about equal
    /// work: a point costs [`OBSERVATION_WORK`] per observation plus one per
    /// camera pair when the pair blocks are formed (the Schur complement's
    /// work grows with the square of the track length).
    /// `with_pairs`: whether elimination will form camera-pair blocks (not for the
    /// iterative solver); `shared`: the shared blocks whose exact diagonal
    /// blocks elimination sums (the folded iterative solver).
    pub fn split<C: CameraModel>(
        problem: &Problem<C>,
        pattern: &Pattern,
        n: usize,
        with_pairs: bool,
        shared: Option<Arc<SharedPlan>>,
    ) -> Vec<Chunk> {
        Chunk::split_tracks(C::DIM, problem.tracks(), pattern, n, with_pairs, shared)
    }

    /// [`Chunk::split`] for camera blocks of size `dim`.
    pub(crate) fn split_tracks(
        dim: usize,
        problem: Tracks,
        pattern: &Pattern,
        n: usize,
        with_pairs: bool,
        shared: Option<Arc<SharedPlan>>,
    ) -> Vec<Chunk> {
        let ranges = problem.point_start;
        let np = problem.num_points();
        let work = |a: usize| point_work(ranges, pattern, with_pairs, a);
        let total: usize = (0..np).map(work).sum();
        let store_w = stores_w(dim, problem.observations.len(), with_pairs);
        let mut chunks = Vec::with_capacity(n);
        let (mut start, mut done) = (0, 0);
        for k in 0..n {
            let target = total * (k + 1) / n;
            let mut end = start;
            while end < np && (done + work(end) <= target || k + 1 == n) {
                done += work(end);
                end += 1;
            }
            let obs = ranges[start]..ranges[end];
            let cams = problem.observations[obs.clone()].iter().map(|o| o.camera);
            chunks.push(Chunk::new(
                dim,
                start..end,
                obs.clone(),
                problem.num_cameras,
                pattern,
                with_pairs,
                store_w,
                shared.clone(),
                cams,
            ));
            start = end;
        }
        chunks
    }
}

/// Point `a`'s share of a chunk's work in [`Chunk::split`]:
/// [`OBSERVATION_WORK`] per observation, plus one per camera pair when the
/// pair blocks are formed.
fn point_work(ranges: &[usize], pattern: &Pattern, with_pairs: bool, a: usize) -> usize {
    let pairs = if with_pairs {
        pattern.pair_start[a + 1] - pattern.pair_start[a]
    } else {
        0
    };
    OBSERVATION_WORK * (ranges[a + 1] - ranges[a]) + pairs
}

/// W = J_pᵀJ_c of one observation (J_c 2×D, J_p 2×3, row-major) into
/// `out` (3×D): the one formula for W, used where the evaluation stores it
/// and where a kernel forms it ([`Chunk::w_stored_or_formed`]), so that a
/// formed W has the stored one's bits. (An out-parameter: returned by
/// value, the array cost a memset and a memcpy per observation.)
#[inline(always)]
pub(crate) fn w_of<M: MulAdd>(jc: &[f64], jp: &[f64], dim: usize, out: &mut [f64]) {
    for i in 0..3 {
        for k in 0..dim {
            out[i * dim + k] = M::dot2([jp[i], jp[3 + i]], [jc[k], jc[dim + k]]);
        }
    }
}

/// W x (3 entries) of one observation in product form, J_pᵀ(J_c x), from
/// its J_c (2×D) and J_p (2×3) and a camera vector x (D): 2·D + 6
/// multiply-adds, where forming W first ([`w_of`]) and then multiplying
/// took 9·D. For the kernels where W is not stored: the back substitution,
/// the matrix-free product and the acceleration (rounding differs from the
/// stored W's product; the elimination, which needs W itself, forms it).
#[inline(always)]
pub(crate) fn w_times<M: MulAdd>(jc: &[f64], jp: &[f64], dim: usize, x: &[f64]) -> [f64; 3] {
    let mut t = [0.0; 2];
    for (r, t) in t.iter_mut().enumerate() {
        let row = &jc[r * dim..(r + 1) * dim];
        let mut s = 0.0;
        for k in 0..dim {
            s = M::mul_add(row[k], x[k], s);
        }
        *t = s;
    }
    std::array::from_fn(|i| M::dot2([jp[i], jp[3 + i]], t))
}

/// out += Wᵀ v (D entries) of one observation in product form, J_cᵀ(J_p v):
/// 2·D + 6 multiply-adds (see [`w_times`]).
#[inline(always)]
pub(crate) fn add_wt_times<M: MulAdd>(
    jc: &[f64],
    jp: &[f64],
    dim: usize,
    v: [f64; 3],
    out: &mut [f64],
) {
    let t = [
        M::dot3([jp[0], jp[1], jp[2]], v),
        M::dot3([jp[3], jp[4], jp[5]], v),
    ];
    for k in 0..dim {
        out[k] += M::dot2([jc[k], jc[dim + k]], t);
    }
}

impl Chunk {
    /// W_ακ (3×D, row-major) of local observation `lo` into `out` (3·D
    /// entries, a kernel's local array: see `schur::local`): copied where
    /// the chunk stores W (`STORED`, a parameter of the kernel, so that the
    /// test is not in its loop: there it cost ladybug's elimination 15 %),
    /// otherwise formed from the stored J_c and J_p ([`w_of`]): 3·D doubles
    /// less per observation (18 MB on dubrovnik) for 6·D multiply-adds
    /// where it is read.
    #[inline(always)]
    pub(crate) fn w_stored_or_formed<M: MulAdd, const STORED: bool>(
        &self,
        lo: usize,
        dim: usize,
        out: &mut [f64],
    ) {
        let span = 3 * dim;
        if STORED {
            out[..span].copy_from_slice(&self.w[lo * span..(lo + 1) * span]);
        } else {
            let (jc, jp) = self.jacobians(lo, dim);
            w_of::<M>(jc, jp, dim, out);
        }
    }

    /// b += W_ακ x for local observation `lo` and its camera's vector x (D):
    /// with W read in place where the chunk stores it (`STORED`; a local
    /// copy cost a memcpy per observation), otherwise in product form
    /// ([`w_times`]).
    #[inline(always)]
    pub(crate) fn add_w_times<M: MulAdd, const STORED: bool>(
        &self,
        lo: usize,
        dim: usize,
        x: &[f64],
        b: &mut [f64; 3],
    ) {
        if STORED {
            let w = &self.w[lo * 3 * dim..(lo + 1) * 3 * dim];
            for r in 0..3 {
                let mut s = 0.0;
                for k in 0..dim {
                    s = M::mul_add(w[r * dim + k], x[k], s);
                }
                b[r] += s;
            }
        } else {
            let (jc, jp) = self.jacobians(lo, dim);
            let wx = w_times::<M>(jc, jp, dim, x);
            for r in 0..3 {
                b[r] += wx[r];
            }
        }
    }

    /// J_c (2×D) and J_p (2×3) of local observation `lo`.
    #[inline(always)]
    pub(crate) fn jacobians(&self, lo: usize, dim: usize) -> (&[f64], &[f64]) {
        (
            &self.jc[lo * 2 * dim..(lo + 1) * 2 * dim],
            &self.jp[lo * 6..lo * 6 + 6],
        )
    }

    /// W of local observation `lo` outside the kernels (the covariance),
    /// with the multiply-adds of the kernels this machine runs, so that W
    /// has their bits.
    pub(crate) fn w_block_here(&self, lo: usize, dim: usize) -> [f64; 3 * MAX_DIM] {
        let mut w = [0.0; 3 * MAX_DIM];
        let out = &mut w[..3 * dim];
        match (crate::simd::v3(), self.w.is_empty()) {
            (true, true) => self.w_stored_or_formed::<Fused, false>(lo, dim, out),
            (true, false) => self.w_stored_or_formed::<Fused, true>(lo, dim, out),
            (false, true) => self.w_stored_or_formed::<Separate, false>(lo, dim, out),
            (false, false) => self.w_stored_or_formed::<Separate, true>(lo, dim, out),
        }
        w
    }
}

/// The distinct values of `values` (each below `n`) in ascending order: a
/// sort and dedup's result. Marks in a table of n when there are many
/// values (the sorts took 4 ms of dubrovnik's set-up); sorts when they
/// are few next to n (a chunk's pairs among all of a large problem's).
pub(crate) fn ascending_distinct(n: usize, values: impl Iterator<Item = u32>) -> Vec<u32> {
    let mut values: Vec<u32> = values.collect();
    if values.len() < n / 8 {
        values.sort_unstable();
        values.dedup();
        return values;
    }
    let mut seen = vec![false; n];
    for v in values {
        seen[v as usize] = true;
    }
    (0..n as u32).filter(|&v| seen[v as usize]).collect()
}

impl Chunk {
    /// Elimination will sum the kept pair blocks of `plan` (the chain
    /// preconditioner).
    pub fn set_chain(&mut self, plan: Arc<ChainPlan>, dim: usize) {
        self.s_chain = vec![0.0; dim * dim * plan.slot_cameras.len()];
        self.chain = Some(plan);
    }
}

/// A pool of `threads` worker threads, lent for one solve. Pools are kept
/// when their solve ends and lent again to the next solve of the same
/// thread count, so that a process running many solves (Python, the
/// benches) starts no new threads, and each thread's scratch memory (faer's
/// matrix-multiply packing buffer is per thread and kept for the thread's
/// life: vendor/README.md) is reserved once. Solves running at the same
/// time each get their own pool, as before: a pool is never shared, so one
/// solve's callback (Python's, which takes the GIL) cannot hold up another.
pub(crate) fn thread_pool(threads: usize) -> crate::error::Result<PoolLease> {
    let idle = IDLE_POOLS.lock().ok().and_then(|mut pools| {
        let at = pools
            .iter()
            .position(|p| p.current_num_threads() == threads)?;
        Some(pools.swap_remove(at))
    });
    let pool = match idle {
        Some(pool) => pool,
        None => std::sync::Arc::new(
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .map_err(|e| crate::error::Error::Threads {
                    threads,
                    message: e.to_string(),
                })?,
        ),
    };
    Ok(PoolLease { pool: Some(pool) })
}

/// The pools no solve is using; at most [`MAX_IDLE_POOLS`] are kept.
static IDLE_POOLS: std::sync::Mutex<Vec<std::sync::Arc<rayon::ThreadPool>>> =
    std::sync::Mutex::new(Vec::new());

/// Idle pools kept beyond this many are dropped (their threads end).
const MAX_IDLE_POOLS: usize = 4;

/// A lent pool: dereferences to it, and goes back to the idle pools when
/// dropped (unless a clone of its `Arc` is still held, or enough are kept).
pub(crate) struct PoolLease {
    pool: Option<std::sync::Arc<rayon::ThreadPool>>,
}

impl std::ops::Deref for PoolLease {
    type Target = std::sync::Arc<rayon::ThreadPool>;
    fn deref(&self) -> &Self::Target {
        self.pool
            .as_ref()
            .expect("a lease holds its pool until dropped")
    }
}

impl Drop for PoolLease {
    fn drop(&mut self) {
        let Some(pool) = self.pool.take() else { return };
        if std::sync::Arc::strong_count(&pool) != 1 {
            return;
        }
        if let Ok(mut pools) = IDLE_POOLS.lock() {
            if pools.len() < MAX_IDLE_POOLS {
                pools.push(pool);
            }
        }
    }
}

/// Runs `f` on every chunk in parallel in `pool`.
#[inline]
pub(crate) fn for_each_chunk(
    pool: &rayon::ThreadPool,
    chunks: &mut [Chunk],
    f: impl Fn(&mut Chunk) + Send + Sync,
) {
    each_chunk(pool, chunks, &f);
}

/// [`for_each_chunk`] through a trait object: rayon's machinery (the
/// install, the split, the jobs) is compiled once, not once per closure of
/// every camera type (about a thousand copies, a fifth of the binary); a
/// chunk's work is one indirect call.
#[inline(never)]
fn each_chunk(
    pool: &rayon::ThreadPool,
    chunks: &mut [Chunk],
    f: &(dyn Fn(&mut Chunk) + Send + Sync),
) {
    pool.install(|| chunks.par_iter_mut().for_each(f));
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two chunks get about equal work: observations weigh
    /// `OBSERVATION_WORK` each, and camera pairs one each only when the
    /// elimination forms them. The problem's first points have long tracks
    /// (8 views, 28 pairs) and the rest short ones (2 views, 1 pair), so a
    /// split that counted pairs wrongly is far off: the old weights (one per
    /// observation and per pair, always) left the chunks 828 and 880 apart.
    #[test]
    fn chunks_split_the_observations_and_the_formed_pairs_evenly() {
        use crate::camera::KanataniCamera;
        use crate::problem::{Observation, Problem};
        let cams: Vec<KanataniCamera> = (0..8)
            .map(|k| KanataniCamera {
                f: 500.0,
                u0: 320.0,
                v0: 240.0,
                t: [k as f64, 0.0, -5.0],
                r: crate::so3::exp(&[0.0, 0.0, 0.0]),
            })
            .collect();
        let (mut points, mut obs) = (Vec::new(), Vec::new());
        for a in 0..70u32 {
            points.push([a as f64 * 0.01, 0.0, 0.0]);
            let views = if a < 10 { 0..8 } else { a % 7..a % 7 + 2 };
            for k in views {
                obs.push(Observation {
                    camera: k,
                    point: a,
                    xy: [320.0, 240.0],
                });
            }
        }
        let problem = Problem::new(cams, points, obs).unwrap();
        let pattern = Pattern::new(&problem);
        let ranges = problem.point_ranges();
        // A long track: 8 observations and 28 pairs; a short one: 2 and 1.
        assert_eq!(
            point_work(ranges, &pattern, true, 0),
            8 * OBSERVATION_WORK + 28
        );
        assert_eq!(point_work(ranges, &pattern, false, 0), 8 * OBSERVATION_WORK);
        assert_eq!(
            point_work(ranges, &pattern, true, 10),
            2 * OBSERVATION_WORK + 1
        );
        for with_pairs in [false, true] {
            let work = |a: usize| point_work(ranges, &pattern, with_pairs, a);
            let chunks = Chunk::split(&problem, &pattern, 2, with_pairs, None);
            let [w0, w1] = [0, 1].map(|c| chunks[c].points.clone().map(work).sum::<usize>());
            // Each boundary lies within one point's work below its target,
            // so two chunks differ by less than twice the largest point's.
            let largest = (0..problem.num_points()).map(work).max().unwrap();
            assert!(
                w0.abs_diff(w1) < 2 * largest,
                "{with_pairs}: {w0} against {w1}"
            );
        }
    }

    /// The table (up to 1024 cameras) and the map (beyond) number the
    /// pairs alike: in the order they are first seen.
    #[test]
    fn the_pair_table_and_the_pair_map_number_pairs_alike() {
        let nc = 300u32;
        let keys: Vec<(u32, u32)> = (0..20_000u32)
            .map(|i| {
                let a = (i * 7919) % nc;
                let b = (a + 1 + (i * 104_729) % 40) % nc;
                (a.min(b), a.max(b))
            })
            .filter(|(a, b)| a != b)
            .collect();
        let mut table = PairIndex::new(nc as usize);
        assert!(matches!(table, PairIndex::Table { .. }));
        let mut map = PairIndex::Map(HashMap::default());
        let (mut from_table, mut from_map) = (Vec::new(), Vec::new());
        let ids_table: Vec<u32> = keys.iter().map(|&k| table.id(k, &mut from_table)).collect();
        let ids_map: Vec<u32> = keys.iter().map(|&k| map.id(k, &mut from_map)).collect();
        assert_eq!(ids_table, ids_map);
        assert_eq!(from_table, from_map);
        // Ids are first-seen order, and each pair appears once.
        let mut distinct = from_table.clone();
        distinct.sort_unstable();
        distinct.dedup();
        assert_eq!(distinct.len(), from_table.len());
        assert_eq!(from_table[ids_table[0] as usize], keys[0]);
        assert!(matches!(PairIndex::new(2000), PairIndex::Map(_)));
    }

    #[test]
    fn ascending_distinct_is_a_sort_and_dedup() {
        for (n, len) in [(10usize, 1000usize), (100_000, 50)] {
            let values: Vec<u32> = (0..len).map(|i| ((i * 7919) % n) as u32).collect();
            let mut expected = values.clone();
            expected.sort_unstable();
            expected.dedup();
            assert_eq!(ascending_distinct(n, values.into_iter()), expected);
        }
    }

    #[test]
    fn the_chain_follows_the_cameras_by_visibility_not_by_index() {
        // 40 cameras on a ring, numbered out of ring order: ring position i
        // holds camera perm[i]. Neighbours on the ring share 3 points, the
        // next ones 1.
        let n = 40u32;
        let perm: Vec<u32> = (0..n).map(|i| (i * 7 + 3) % n).collect();
        let (mut pairs, mut point_pairs) = (Vec::new(), Vec::new());
        for i in 0..n {
            for (d, weight) in [(1, 3), (2, 1)] {
                let (a, b) = (perm[i as usize], perm[((i + d) % n) as usize]);
                pairs.push((a.min(b), a.max(b)));
                for _ in 0..weight {
                    point_pairs.push((pairs.len() - 1) as u32);
                }
            }
        }
        let pattern = Pattern {
            pairs,
            pair_start: vec![0, point_pairs.len()],
            point_pairs,
            max_track: 2,
        };
        let plan = ChainPlan::new(&pattern, n as usize);
        let on_ring = |c: u32| perm.iter().position(|&p| p == c).unwrap() as i64;
        assert_eq!(plan.order[0], 0);
        assert_eq!(plan.order.len(), n as usize);
        for w in plan.order.windows(2) {
            let d = (on_ring(w[0]) - on_ring(w[1])).rem_euclid(n as i64);
            assert!(
                d == 1 || d == n as i64 - 1,
                "not along the ring: {:?}",
                plan.order
            );
        }
        // Kept: the pairs within a cluster or between neighbouring clusters
        // (not the ring's closing pairs, 4 clusters apart).
        let cluster = |c: u32| plan.position[c as usize] as usize / ChainPlan::CLUSTER;
        let mut kept = 0;
        for (p, &(a, b)) in pattern.pairs.iter().enumerate() {
            let near = cluster(a).abs_diff(cluster(b)) <= 1;
            assert_eq!(plan.slot[p] != ChainPlan::NONE, near);
            if near {
                let s = plan.slot[p] as usize;
                let (r, c) = plan.slot_cameras[s];
                assert!(plan.position[r as usize] < plan.position[c as usize]);
                assert_eq!((r.min(c), r.max(c)), (a, b));
                kept += 1;
            }
        }
        assert_eq!(kept, plan.slot_cameras.len());
        assert!(kept < pattern.pairs.len());
    }
}
