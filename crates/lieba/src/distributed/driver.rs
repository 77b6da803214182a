//! The driver: the cameras, the reduced camera system and the LM loop of
//! one machine (`lm`), over points that are requests to the shards.

use super::wire::{self, Cursor, Op, BEHIND, INDEFINITE, MESSAGE, OK, UNDERDETERMINED};
use crate::blocks::{thread_pool, Chunk, Pattern};
use crate::camera::CameraModel;
use crate::error::{Error, Result};
use crate::gauge::{Gauge, GaugeParams};
use crate::linear::ReducedSystem;
use crate::lm::points::{CameraSums, PointSide};
use crate::lm::trial::Solver;
use crate::lm::{iterate_with, rms_of};
use crate::options::Options;
use crate::problem::Layout;
use crate::summary::{Counts, IterationRecord, Summary};
use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::Instant;

/// How requests reach the shards: `call` sends one request to every shard
/// and returns their replies in shard order (an `Err` ends the solve with
/// that message). The transport restarts a shard that died and brings it
/// back to where the others are (the Python package replays the requests
/// since the shard's last checkpoint), so a solve sees no failure it can
/// recover from.
pub trait Transport: Send {
    fn call(&mut self, request: &[f64]) -> std::result::Result<Vec<Vec<f64>>, String>;
}

/// The result of a distributed solve.
pub struct Distributed<C> {
    pub summary: Summary,
    /// The refined cameras, in the caller's frame (the shards hold the
    /// points; [`super::Shard::points`]).
    pub cameras: Vec<C>,
    pub shards: usize,
    /// Bytes of requests sent (to all shards together) and of replies
    /// received, over the whole solve.
    pub bytes_sent: u64,
    pub bytes_received: u64,
    /// Requests (each to every shard).
    pub requests: u64,
    /// The size of the single-machine reduced camera system's blocks (its
    /// camera blocks and camera-pair blocks, lower halves not counted
    /// apart), bytes.
    pub reduced_system_bytes: u64,
    /// Per shard: points, observations, cameras touched, camera pairs.
    pub shard_counts: Vec<[usize; 4]>,
}

/// What each shard said at [`Op::Info`].
struct ShardInfo {
    touched: Vec<u32>,
    /// The driver's index of each of the shard's camera pairs.
    pairs: Vec<u32>,
    points: usize,
    observations: usize,
}

/// Solves the problem whose points the shards behind `transport` hold:
/// the same preprocessing, LM loop and summary as [`crate::solve`]. On
/// return the shards' points are back in the caller's frame.
pub fn solve<C: GaugeParams>(
    transport: &mut dyn Transport,
    options: &Options,
    mut callback: impl FnMut(&IterationRecord) -> bool + Send,
) -> Result<Distributed<C>> {
    options.validate()?;
    let start = Instant::now();
    let dim = C::DIM;
    let mut link = Link {
        transport,
        sent: 0,
        received: 0,
        requests: 0,
    };
    // What the shards hold: the cameras (shard 0's copy) and the counts.
    let infos = link.call(&[Op::Info as u8 as f64])?;
    let mut cameras: Vec<C> = Vec::new();
    let mut caller_fixed: Vec<u32> = Vec::new();
    let mut seen_count: Vec<u64> = Vec::new();
    let mut layout: Option<Layout> = None;
    let (mut np, mut no, mut free_points, mut any_fixed_point) = (0usize, 0usize, 0usize, false);
    let mut shards = Vec::with_capacity(infos.len());
    let mut pair_index: HashMap<(u32, u32), u32> = HashMap::new();
    let mut pairs: Vec<(u32, u32)> = Vec::new();
    for (s, reply) in infos.iter().enumerate() {
        let mut r = Cursor::new(reply, "shard's information");
        status(&mut r, s)?;
        let nc = r.index()?;
        let (p, o, f, a) = (r.index()?, r.index()?, r.index()?, r.one()? != 0.0);
        if s == 0 {
            cameras = (0..nc)
                .map(|_| r.take(C::WIRE_LEN).map(C::from_wire))
                .collect::<Result<_>>()?;
            caller_fixed = r.take(nc)?.iter().map(|&f| f as u32).collect();
            layout = read_layout(&mut r, nc * dim)?;
            seen_count = vec![0; nc];
        } else if nc != cameras.len() {
            return Err(Error::Distributed(format!(
                "shard {s} has {nc} cameras, shard 0 {}: the shards read different problems",
                cameras.len()
            )));
        }
        if s > 0 {
            r.take(nc * C::WIRE_LEN)?;
            r.take(nc)?;
            read_layout(&mut r, nc * dim)?;
        }
        for (k, &n) in r.take(nc)?.iter().enumerate() {
            seen_count[k] += n as u64;
        }
        let nt = r.index()?;
        let touched = r.take(nt)?.iter().map(|&k| k as u32).collect();
        let npairs = r.index()?;
        let mut mine = Vec::with_capacity(npairs);
        for ab in r.take(2 * npairs)?.chunks_exact(2) {
            let key = (ab[0] as u32, ab[1] as u32);
            let id = *pair_index.entry(key).or_insert_with(|| {
                pairs.push(key);
                (pairs.len() - 1) as u32
            });
            mine.push(id);
        }
        np += p;
        no += o;
        free_points += f;
        any_fixed_point |= a;
        shards.push(ShardInfo {
            touched,
            pairs: mine,
            points: p,
            observations: o,
        });
    }
    let nc = cameras.len();

    // Preprocessing, as `crate::preprocess` does on one machine.
    let seen: Vec<bool> = seen_count.iter().map(|&n| n > 0).collect();
    let gauge = Gauge::choose_from(
        &cameras,
        &caller_fixed,
        &seen,
        any_fixed_point,
        options.gauge_axis,
    )?;
    let mut fixed: Vec<u32> = caller_fixed
        .iter()
        .zip(&gauge.fixed)
        .map(|(a, b)| a | b)
        .collect();
    let all = (1u32 << dim) - 1;
    // A shared parameter is held in every copy or in none.
    if let Some(layout) = &layout {
        layout.unify(&mut fixed, dim);
    }
    let free_camera: usize = match &layout {
        Some(layout) => layout.num_free(&fixed, dim),
        None => fixed.iter().map(|f| (all & !f).count_ones() as usize).sum(),
    };
    let num_unknowns = 3 * free_points + free_camera;
    let dof = 2 * no as i64 - (num_unknowns - gauge.free_freedoms.min(num_unknowns)) as i64;
    if no == 0 || num_unknowns == 0 {
        return Err(Error::NothingToSolve {
            observations: no,
            unknowns: num_unknowns,
        });
    }
    if let Some(camera) = (0..nc).find(|&k| !seen[k] && fixed[k] & all != all) {
        return Err(Error::UnobservedCamera { camera });
    }
    let threads = options.resolved_threads();
    let pattern = Pattern {
        pairs,
        pair_start: vec![0],
        point_pairs: Vec::new(),
        max_track: 0,
    };
    let rcs = match &layout {
        Some(layout) => ReducedSystem::folded(
            options.linear_solver,
            layout.unknowns(),
            layout.block_starts(),
            dim,
            &pattern,
            threads,
        )?,
        None => ReducedSystem::new(
            options.linear_solver,
            options.preconditioner,
            nc,
            dim,
            &pattern,
            threads,
        )?,
    };
    if rcs.chain_plan().is_some() {
        return Err(Error::Distributed(
            "the chain preconditioner is not distributed yet (the shards do not sum its link \
             blocks): use --preconditioner jacobi"
                .into(),
        ));
    }
    if rcs.shared_plan().is_some() {
        return Err(Error::Distributed(
            "the iterative solver over cameras that share parameters is not distributed yet \
             (its preconditioner needs the shared blocks' own sums): use --linear-solver dense \
             or sparse"
                .into(),
        ));
    }
    let with_pairs = rcs.needs_pairs();
    let mut prepare = vec![Op::Prepare as u8 as f64, f64::from(u8::from(with_pairs))];
    prepare.push(f64::from(u8::from(any_fixed_point)));
    prepare.extend(seen.iter().map(|&s| f64::from(u8::from(s))));
    let replies = link.call(&prepare)?;
    let mut ssr = Some(0.0);
    for (s, reply) in replies.iter().enumerate() {
        let mut r = Cursor::new(reply, "shard's reply");
        status(&mut r, s)?;
        let v = r.one()?;
        ssr = ssr.and_then(|t| v.is_finite().then_some(t + v));
    }
    let initial_rms = if options.loss.is_trivial() {
        None
    } else {
        ssr.map(|s| (s / no.max(1) as f64).sqrt())
    };
    let focal_before = crate::verdict::focal_lengths(&cameras);
    gauge.normalise_cameras(&mut cameras);

    let reduced_system_bytes = 8 * (dim * dim * (nc + pattern.pairs.len())) as u64;
    let shard_counts = shards
        .iter()
        .map(|s| [s.points, s.observations, s.touched.len(), s.pairs.len()])
        .collect();
    let failure = Arc::new(Mutex::new(None::<Error>));
    let sums = vec![Chunk::sums(dim, nc, &pattern, with_pairs)];
    let mut remote = Remote {
        link,
        cameras_new: cameras.clone(),
        scaled: vec![0.0; dim],
        cameras,
        pattern,
        shards,
        sums,
        dc: vec![0.0; nc * dim],
        dc2: vec![0.0; nc * dim],
        request: Vec::new(),
        failure: Arc::clone(&failure),
    };
    let pool = thread_pool(threads)?;
    let mut solver = Solver::new(
        &mut remote,
        rcs,
        &fixed,
        options.initial_damping,
        Arc::clone(&pool),
    );
    let failed = Arc::clone(&failure);
    let mut on_record = move |r: &IterationRecord| {
        // A transport failure stops the loop at the best state; the error
        // is returned below.
        failed.lock().map_or(false, |f| f.is_none()) && callback(r)
    };
    let outcome =
        pool.install(|| iterate_with(&mut solver, options, no, dof, &mut on_record, start));
    drop(solver);
    if let Some(e) = failure.lock().ok().and_then(|mut f| f.take()) {
        return Err(e);
    }
    let mut outcome = outcome?;
    let replies = remote.link.call(&[Op::Restore as u8 as f64])?;
    let mut final_ssr = Some(0.0);
    for (s, reply) in replies.iter().enumerate() {
        let mut r = Cursor::new(reply, "shard's reply");
        status(&mut r, s)?;
        let v = r.one()?;
        final_ssr = final_ssr.and_then(|t| v.is_finite().then_some(t + v));
    }
    let mut cameras = remote.cameras;
    gauge.restore_cameras(&mut cameras);
    let n = no.max(1) as f64;
    let rms = (
        initial_rms.unwrap_or_else(|| rms_of(outcome.initial_cost, no)),
        if options.loss.is_trivial() {
            (2.0 * outcome.cost / n).sqrt()
        } else {
            final_ssr.map_or(f64::NAN, |s| (s / n).sqrt())
        },
    );
    outcome.seconds.total = start.elapsed().as_secs_f64();
    let counts = Counts {
        threads,
        num_cameras: nc,
        num_points: np,
        num_observations: no,
        num_unknowns,
        dof,
    };
    let link = remote.link;
    let mut summary = Summary::assemble(options, &gauge, counts, outcome, rms);
    crate::verdict::judge_cameras(&mut summary, &focal_before, &cameras);
    Ok(Distributed {
        summary,
        cameras,
        shards: replies.len(),
        bytes_sent: link.sent,
        bytes_received: link.received,
        requests: link.requests,
        reduced_system_bytes,
        shard_counts,
    })
}

/// The shared parameter blocks of shard 0's INFO: 0, or 1, the unknown of
/// each of the `n` camera parameters, the number of block starts, the starts.
fn read_layout(r: &mut Cursor, n: usize) -> Result<Option<Layout>> {
    if r.one()? == 0.0 {
        return Ok(None);
    }
    let unknown = r.take(n)?.iter().map(|&u| u as u32).collect();
    let m = r.index()?;
    let starts = r.take(m)?.iter().map(|&b| b as u32).collect();
    Layout::from_parts(unknown, starts).map(Some)
}

/// As [`solve`], the camera type named by `model`
/// ([`CameraModel::wire_model`]: `kanatani`, `bal`, `colmap:MODEL`,
/// `rig:MODEL`); the cameras come back as their wire numbers.
pub fn solve_model(
    model: &str,
    transport: &mut dyn Transport,
    options: &Options,
    callback: &mut (dyn FnMut(&IterationRecord) -> bool + Send),
) -> Result<Distributed<Vec<f64>>> {
    fn typed<C: GaugeParams>(
        t: &mut dyn Transport,
        options: &Options,
        callback: &mut (dyn FnMut(&IterationRecord) -> bool + Send),
    ) -> Result<Distributed<Vec<f64>>> {
        let d = solve::<C>(t, options, callback)?;
        Ok(Distributed {
            cameras: d
                .cameras
                .iter()
                .map(|c| {
                    let mut v = Vec::with_capacity(C::WIRE_LEN);
                    c.to_wire(&mut v);
                    v
                })
                .collect(),
            summary: d.summary,
            shards: d.shards,
            bytes_sent: d.bytes_sent,
            bytes_received: d.bytes_received,
            requests: d.requests,
            reduced_system_bytes: d.reduced_system_bytes,
            shard_counts: d.shard_counts,
        })
    }
    struct Colmap<'a, 'b> {
        t: &'a mut dyn Transport,
        options: &'a Options,
        callback: &'a mut (dyn FnMut(&IterationRecord) -> bool + Send + 'b),
        rig: bool,
    }
    impl crate::intrinsics::ModelVisitor for Colmap<'_, '_> {
        type Output = Result<Distributed<Vec<f64>>>;
        fn visit<M: crate::intrinsics::Intrinsics>(self) -> Self::Output {
            if self.rig {
                typed::<crate::camera::RigCamera<M>>(self.t, self.options, self.callback)
            } else {
                typed::<crate::camera::ColmapCamera<M>>(self.t, self.options, self.callback)
            }
        }
    }
    match model.split_once(':') {
        None if model == "kanatani" => typed::<crate::KanataniCamera>(transport, options, callback),
        None if model == "bal" => typed::<crate::BalCamera>(transport, options, callback),
        Some((kind @ ("colmap" | "rig"), name)) => crate::intrinsics::AnyModel::from_name(name)?
            .visit(Colmap {
                t: transport,
                options,
                callback,
                rig: kind == "rig",
            }),
        _ => Err(Error::Distributed(format!(
            "camera model {model:?}: expected kanatani, bal, colmap:MODEL or rig:MODEL"
        ))),
    }
}

/// Reads a reply's status; a failure becomes the shard's error.
fn status(r: &mut Cursor, shard: usize) -> Result<()> {
    let s = r.one()?;
    if s == OK {
        return Ok(());
    }
    let rest = r.rest();
    Err(match s {
        BEHIND if rest.len() >= 2 => Error::BehindCamera {
            point: rest[0] as usize,
            camera: rest[1] as usize,
        },
        UNDERDETERMINED if rest.len() >= 2 => Error::UnderdeterminedPoint {
            point: rest[0] as usize,
            observations: rest[1] as usize,
        },
        MESSAGE => match wire::message_of(rest) {
            m if m.starts_with("distributed solve: ") => Error::Distributed(m[19..].to_string()),
            m => Error::Distributed(format!("shard {shard}: {m}")),
        },
        other => Error::Distributed(format!("shard {shard} replied with status {other}")),
    })
}

/// The transport and what went through it.
struct Link<'t> {
    transport: &'t mut dyn Transport,
    sent: u64,
    received: u64,
    requests: u64,
}

impl Link<'_> {
    fn call(&mut self, request: &[f64]) -> Result<Vec<Vec<f64>>> {
        let replies = self.transport.call(request).map_err(Error::Distributed)?;
        self.requests += 1;
        self.sent += 8 * (request.len() * replies.len()) as u64;
        self.received += replies.iter().map(|r| 8 * r.len() as u64).sum::<u64>();
        Ok(replies)
    }
}

/// The points, in the shards behind the link.
struct Remote<'t, C> {
    link: Link<'t>,
    cameras: Vec<C>,
    /// The candidate cameras ([`PointSide::retract`]), which become
    /// `cameras` when accepted (the shards form the same).
    cameras_new: Vec<C>,
    /// Scratch: one camera's scaled step.
    scaled: Vec<f64>,
    /// The camera pairs of all shards (only `pairs` is filled).
    pattern: Pattern,
    shards: Vec<ShardInfo>,
    /// One part: the shards' sums, added in shard order.
    sums: Vec<Chunk>,
    /// The camera step and its acceleration, as the shards know them.
    dc: Vec<f64>,
    dc2: Vec<f64>,
    request: Vec<f64>,
    failure: Arc<Mutex<Option<Error>>>,
}

impl<C: CameraModel> Remote<'_, C> {
    /// Sends `op` with `args`; `None` after a failure (recorded, and every
    /// later call short-circuits).
    fn ask(&mut self, op: Op, args: &[&[f64]]) -> Option<Vec<Vec<f64>>> {
        if self.failure.lock().map_or(true, |f| f.is_some()) {
            return None;
        }
        self.request.clear();
        self.request.push(op as u8 as f64);
        args.iter().for_each(|a| self.request.extend_from_slice(a));
        let request = std::mem::take(&mut self.request);
        let result = self.link.call(&request);
        self.request = request;
        match result {
            Ok(replies) => Some(replies),
            Err(e) => {
                self.fail(e);
                None
            }
        }
    }

    fn fail(&self, e: Error) {
        if let Ok(mut f) = self.failure.lock() {
            f.get_or_insert(e);
        }
    }

    /// Runs `read` over each shard's reply after its status; a malformed
    /// reply or a shard's error is a failure. Returns false then, or when
    /// a shard said `INDEFINITE` (`indefinite` set).
    fn each(
        &mut self,
        replies: &[Vec<f64>],
        indefinite: &mut bool,
        mut read: impl FnMut(&mut Self, usize, &mut Cursor) -> Result<()>,
    ) -> bool {
        for (s, reply) in replies.iter().enumerate() {
            let mut r = Cursor::new(reply, "shard's reply");
            if reply.first() == Some(&INDEFINITE) {
                *indefinite = true;
                continue;
            }
            let done = status(&mut r, s).and_then(|()| read(self, s, &mut r));
            if let Err(e) = done {
                self.fail(e);
                return false;
            }
        }
        !*indefinite
    }

    /// Adds shard `s`'s `n` numbers per touched camera into `field`.
    fn add_per_camera(sum: &mut [f64], touched: &[u32], n: usize, r: &mut Cursor) -> Result<()> {
        for &k in touched {
            let k = k as usize;
            for (o, v) in sum[k * n..(k + 1) * n].iter_mut().zip(r.take(n)?) {
                *o += v;
            }
        }
        Ok(())
    }
}

impl<C: CameraModel> PointSide for Remote<'_, C> {
    fn dim(&self) -> usize {
        C::DIM
    }

    fn num_cameras(&self) -> usize {
        self.cameras.len()
    }

    fn pattern(&self) -> &Pattern {
        &self.pattern
    }

    fn evaluate(&mut self, second_order: bool, sums: &mut CameraSums) -> Result<f64> {
        let dim = C::DIM;
        let replies = self
            .link
            .call(&[Op::Evaluate as u8 as f64, f64::from(u8::from(second_order))])?;
        sums.clear();
        let mut cost = 0.0;
        for (s, reply) in replies.iter().enumerate() {
            let mut r = Cursor::new(reply, "shard's reply");
            status(&mut r, s)?;
            cost += r.one()?;
            for &k in &self.shards[s].touched {
                let k = k as usize;
                let g = r.take(dim * dim)?;
                for (o, v) in sums.g[k * dim * dim..(k + 1) * dim * dim].iter_mut().zip(g) {
                    *o += v;
                }
                for (o, v) in sums.g_diag_gn[k * dim..(k + 1) * dim]
                    .iter_mut()
                    .zip(r.take(dim)?)
                {
                    *o += v;
                }
                for (o, v) in sums.gc[k * dim..(k + 1) * dim].iter_mut().zip(r.take(dim)?) {
                    *o += v;
                }
            }
        }
        sums.floor_damping();
        Ok(cost)
    }

    fn eliminate(&mut self, lambda: f64, with_pairs: bool) -> bool {
        let Some(replies) = self.ask(Op::Eliminate, &[&[lambda, f64::from(u8::from(with_pairs))]])
        else {
            return false;
        };
        let dim = C::DIM;
        let dd = dim * dim;
        let mut sums = std::mem::take(&mut self.sums);
        let part = &mut sums[0];
        part.s_diag.fill(0.0);
        part.rhs.fill(0.0);
        part.s_pairs.fill(0.0);
        let mut indefinite = false;
        let ok = self.each(&replies, &mut indefinite, |me, s, r| {
            let shard = &me.shards[s];
            Self::add_per_camera(&mut part.s_diag, &shard.touched, dd, r)?;
            Self::add_per_camera(&mut part.rhs, &shard.touched, dim, r)?;
            if with_pairs {
                for &p in &shard.pairs {
                    let p = p as usize;
                    for (o, v) in part.s_pairs[p * dd..(p + 1) * dd]
                        .iter_mut()
                        .zip(r.take(dd)?)
                    {
                        *o += v;
                    }
                }
            }
            Ok(())
        });
        self.sums = sums;
        ok
    }

    fn partials(&self) -> &[Chunk] {
        &self.sums
    }

    fn product(&mut self, v: &[f64]) {
        let mut sums = std::mem::take(&mut self.sums);
        sums[0].prod.fill(0.0);
        if let Some(replies) = self.ask(Op::Product, &[v]) {
            let part = &mut sums[0];
            self.each(&replies, &mut false, |me, s, r| {
                Self::add_per_camera(&mut part.prod, &me.shards[s].touched, C::DIM, r)
            });
        }
        self.sums = sums;
    }

    fn back_substitute(&mut self, dc: &[f64], dots: &mut (f64, f64, f64)) {
        self.dc.copy_from_slice(dc);
        let Some(replies) = self.ask(Op::BackSubstitute, &[dc]) else {
            return;
        };
        self.each(&replies, &mut false, |_, _, r| {
            let d = r.take(3)?;
            dots.0 += d[0];
            dots.1 += d[1];
            dots.2 += d[2];
            Ok(())
        });
    }

    fn retract(&mut self, dc: &[f64], alpha: f64) {
        // As `Chunks::retract` (the shards form the same cameras).
        let dim = C::DIM;
        for (k, cam) in self.cameras.iter().enumerate() {
            for i in 0..dim {
                self.scaled[i] = alpha * dc[k * dim + i];
            }
            self.cameras_new[k] = cam.retract(&self.scaled);
        }
    }

    fn candidate(&mut self, alpha: f64) -> f64 {
        // The shards retract their cameras by α·Δc as the driver did.
        let dc = std::mem::take(&mut self.dc);
        let replies = self.ask(Op::Candidate, &[&[alpha], &dc]);
        self.dc = dc;
        let Some(replies) = replies else {
            return f64::INFINITY;
        };
        let mut cost = 0.0;
        if !self.each(&replies, &mut false, |_, _, r| {
            cost += r.one()?;
            Ok(())
        }) {
            return f64::INFINITY;
        }
        cost
    }

    fn acceleration_rhs(&mut self, _dc: &[f64], h: f64) {
        let mut sums = std::mem::take(&mut self.sums);
        sums[0].gc2.fill(0.0);
        sums[0].rhs2.fill(0.0);
        if let Some(replies) = self.ask(Op::AccelerationRhs, &[&[h]]) {
            let part = &mut sums[0];
            self.each(&replies, &mut false, |me, s, r| {
                let touched = &me.shards[s].touched;
                Self::add_per_camera(&mut part.gc2, touched, C::DIM, r)?;
                Self::add_per_camera(&mut part.rhs2, touched, C::DIM, r)
            });
        }
        self.sums = sums;
    }

    fn acceleration_back_substitute(&mut self, dc2: &[f64], norms: &mut (f64, f64)) {
        self.dc2.copy_from_slice(dc2);
        let Some(replies) = self.ask(Op::AccelerationBackSubstitute, &[dc2]) else {
            return;
        };
        self.each(&replies, &mut false, |_, _, r| {
            let n = r.take(2)?;
            norms.0 += n[0];
            norms.1 += n[1];
            Ok(())
        });
    }

    fn keep_acceleration(&mut self) {
        // As the camera side's own Δc (`trial.rs`), so that the shards
        // retract by the same step.
        for i in 0..self.dc.len() {
            self.dc[i] += 0.5 * self.dc2[i];
        }
        if let Some(replies) = self.ask(Op::KeepAcceleration, &[]) {
            self.each(&replies, &mut false, |_, _, _| Ok(()));
        }
    }

    fn accept(&mut self) {
        self.cameras.copy_from_slice(&self.cameras_new);
        if let Some(replies) = self.ask(Op::Accept, &[]) {
            self.each(&replies, &mut false, |_, _, _| Ok(()));
        }
    }

    fn non_finite(&mut self) -> Error {
        let Some(replies) = self.ask(Op::NonFinite, &[]) else {
            return Error::NonFiniteCost;
        };
        for (s, reply) in replies.iter().enumerate() {
            let mut r = Cursor::new(reply, "shard's reply");
            if let Err(e) = status(&mut r, s) {
                return e;
            }
            if let Ok(&[1.0, camera, point]) = r.take(3) {
                return Error::NonFiniteResidual {
                    camera: camera as usize,
                    point: point as usize,
                };
            }
        }
        Error::NonFiniteCost
    }
}
