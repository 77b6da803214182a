//! One shard: some points, all their observations and a copy of the
//! cameras, answering the driver's requests ([`super::wire::Op`]) with its
//! partial sums. Its points live in chunks on its own threads, as on one
//! machine ([`crate::lm::points::Chunks`]).

use super::wire::{self, Cursor, Op, BEHIND, INDEFINITE, OK, UNDERDETERMINED};
use crate::blocks::{thread_pool, Chunk, Pattern, PoolLease};
use crate::camera::{BalCamera, CameraModel, ColmapCamera, KanataniCamera, RigCamera};
use crate::error::{Error, Result};
use crate::gauge::{Gauge, GaugeParams};
use crate::intrinsics::AnyModel;
use crate::lm::points::{first_non_finite, CameraSums, Chunks, PointSide};
use crate::options::Options;
use crate::problem::{Observation, Problem};
use std::path::Path;

/// A shard of a distributed solve, of any camera model (the type is
/// rebuilt in the shard's process from [`CameraModel::wire_model`]).
pub struct Shard(Box<dyn AnyShard>);

/// What a shard does, whatever its camera model ([`ShardOf`]).
trait AnyShard: Send + Sync {
    fn handle(&mut self, request: &[f64]) -> Vec<f64>;
    fn points(&self) -> (&[u64], &[[f64; 3]]);
    fn counts(&self) -> (usize, usize);
    fn observations(&self) -> Vec<(u32, u64, [f64; 2])>;
    fn model(&self) -> String;
}

impl<C: GaugeParams> AnyShard for ShardOf<C> {
    fn handle(&mut self, request: &[f64]) -> Vec<f64> {
        ShardOf::handle(self, request)
    }
    fn points(&self) -> (&[u64], &[[f64; 3]]) {
        (&self.file_index, &self.problem().points)
    }
    fn counts(&self) -> (usize, usize) {
        (
            self.problem().num_points(),
            self.problem().num_observations(),
        )
    }
    fn observations(&self) -> Vec<(u32, u64, [f64; 2])> {
        self.problem()
            .all_observations()
            .iter()
            .map(|o| (o.camera, self.file_index[o.point as usize], o.xy))
            .collect()
    }
    fn model(&self) -> String {
        C::wire_model()
    }
}

impl Shard {
    fn of<C: GaugeParams>(problem: Problem<C>, ids: Vec<u64>, options: &Options) -> Result<Shard> {
        Ok(Shard(Box::new(ShardOf::new(problem, ids, options)?)))
    }

    /// Shard `index` of `count` of the BAL file or the COLMAP model (a
    /// directory) at `path` ([`Shard::from_bal`], [`Shard::from_colmap`]).
    pub fn from_path(
        path: &Path,
        index: usize,
        count: usize,
        options: &Options,
    ) -> Result<(Shard, Vec<String>)> {
        if path.is_dir() {
            Shard::from_colmap(path, index, count, options)
        } else {
            Shard::from_bal(path, index, count, options)
        }
    }

    /// Shard `index` of `count` of a BAL file: one pass over the
    /// observation lines assigns the points ([`super::shard_of_points`]),
    /// a second reads this shard's points and observations only. Returns
    /// the reader's warnings too.
    pub fn from_bal(
        path: &Path,
        index: usize,
        count: usize,
        options: &Options,
    ) -> Result<(Shard, Vec<String>)> {
        check_index(index, count)?;
        let scan = crate::io::bal::scan_bal(path)?;
        let shard_of = super::shard_of_points(
            &scan.first_camera,
            &scan.observations_per_point,
            scan.num_cameras,
            count,
        );
        let keep: Vec<bool> = shard_of.into_iter().map(|k| k == index as u32).collect();
        drop(scan);
        if !keep.contains(&true) {
            return Err(empty_shard(path, index, count));
        }
        let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
        let len = file.metadata().map_err(|e| Error::io(path, e))?.len();
        let reader = std::io::BufReader::with_capacity(1 << 20, file);
        let (problem, warnings, file_index) =
            crate::io::bal::read_bal_part(path, reader, len, Some(&keep))?;
        let ids = file_index.into_iter().map(u64::from).collect();
        Ok((Shard::of(problem, ids, options)?, warnings))
    }

    /// Shard `index` of `count` of a COLMAP model (text or binary): the
    /// shard reads the model, makes the problem COLMAP's bundle adjuster
    /// would solve with `options` (as `lieba solve` does: refined and held
    /// parameters, shared cameras, rigs) and keeps its part; the point
    /// indices are the problem's (`write_colmap` writes the result back).
    /// Returns the setup's warnings.
    pub fn from_colmap(
        path: &Path,
        index: usize,
        count: usize,
        options: &Options,
    ) -> Result<(Shard, Vec<String>)> {
        check_index(index, count)?;
        let (scene, mut warnings) =
            crate::io::read_scene(path, crate::io::Format::guess_input(path)?)?;
        struct Part<'a> {
            scene: &'a crate::io::Scene,
            options: &'a Options,
            index: usize,
            count: usize,
        }
        impl crate::io::VisitColmap for Part<'_> {
            type Output = Result<(Shard, Vec<String>)>;
            fn visit<C: crate::io::ImageCamera>(self) -> Self::Output {
                let mut cp = crate::io::ColmapProblem::<C>::new(self.scene, self.options)?;
                let warnings = std::mem::take(&mut cp.warnings);
                let ids = assignment(&cp.problem, self.count)?.swap_remove(self.index);
                let part = encode_part(&cp.problem, &ids);
                drop(cp);
                let (problem, ids) = decode_part::<C>(&part)?;
                Ok((Shard::of(problem, ids, self.options)?, warnings))
            }
        }
        let (shard, w) = crate::io::visit_colmap(
            &scene,
            Part {
                scene: &scene,
                options,
                index,
                count,
            },
        )??;
        warnings.extend(w);
        Ok((shard, warnings))
    }

    /// A shard from a part made by [`split`] of a problem of camera model
    /// `model` ([`CameraModel::wire_model`]).
    pub fn from_part(model: &str, part: &[f64], options: &Options) -> Result<Shard> {
        struct Build<'a> {
            part: &'a [f64],
            options: &'a Options,
            rig: bool,
        }
        impl crate::intrinsics::ModelVisitor for Build<'_> {
            type Output = Result<Shard>;
            fn visit<M: crate::intrinsics::Intrinsics>(self) -> Self::Output {
                if self.rig {
                    Shard::build::<RigCamera<M>>(self.part, self.options)
                } else {
                    Shard::build::<ColmapCamera<M>>(self.part, self.options)
                }
            }
        }
        let colmap = |name: &str, rig| -> Result<Shard> {
            AnyModel::from_name(name)?.visit(Build { part, options, rig })
        };
        match model.split_once(':') {
            None if model == "kanatani" => Shard::build::<KanataniCamera>(part, options),
            None if model == "bal" => Shard::build::<BalCamera>(part, options),
            Some(("colmap", name)) => colmap(name, false),
            Some(("rig", name)) => colmap(name, true),
            _ => Err(Error::Distributed(format!(
                "camera model {model:?}: expected kanatani, bal, colmap:MODEL or rig:MODEL"
            ))),
        }
    }

    fn build<C: GaugeParams>(part: &[f64], options: &Options) -> Result<Shard> {
        let (p, ids) = decode_part::<C>(part)?;
        Shard::of(p, ids, options)
    }

    /// The camera model's name ([`CameraModel::wire_model`]).
    pub fn model(&self) -> String {
        self.0.model()
    }

    /// Answers one request; failures are replies too (status first).
    pub fn handle(&mut self, request: &[f64]) -> Vec<f64> {
        self.0.handle(request)
    }

    /// Per point of the shard: its index in the whole problem, and its
    /// coordinates now (the caller's frame after [`Op::Restore`]).
    pub fn points(&self) -> (&[u64], &[[f64; 3]]) {
        self.0.points()
    }

    /// Points and observations of the shard.
    pub fn counts(&self) -> (usize, usize) {
        self.0.counts()
    }

    /// The shard's observations (camera, index of the point in the whole
    /// problem, x, y), by point then camera: for writing the result.
    pub fn observations(&self) -> Vec<(u32, u64, [f64; 2])> {
        self.0.observations()
    }
}

fn check_index(index: usize, count: usize) -> Result<()> {
    if count == 0 || index >= count {
        return Err(Error::Distributed(format!(
            "shard {index} of {count}: the index must be below the count, the count at least 1"
        )));
    }
    Ok(())
}

fn empty_shard(path: &Path, index: usize, count: usize) -> Error {
    Error::Distributed(format!(
        "{}: shard {index} of {count} gets no point (the cameras' clusters leave it \
         empty): use fewer shards",
        path.display()
    ))
}

/// Splits a problem into the parts of `count` shards ([`Shard::from_part`]),
/// by the assignment of [`super::shard_of_points`]. Points no observation
/// names go nowhere.
pub fn split<C: CameraModel>(problem: &Problem<C>, count: usize) -> Result<Vec<Vec<f64>>> {
    Ok(assignment(problem, count)?
        .iter()
        .map(|ids| encode_part(problem, ids))
        .collect())
}

/// The points of each of `count` shards ([`super::shard_of_points`]).
fn assignment<C: CameraModel>(problem: &Problem<C>, count: usize) -> Result<Vec<Vec<usize>>> {
    check_index(0, count)?;
    let mut first = vec![u32::MAX; problem.num_points()];
    let mut length = vec![0u32; problem.num_points()];
    for o in problem.observations() {
        let f = &mut first[o.point as usize];
        *f = (*f).min(o.camera);
        length[o.point as usize] += 1;
    }
    let shard_of = super::shard_of_points(&first, &length, problem.num_cameras(), count);
    let mut ids = vec![Vec::new(); count];
    for (a, &k) in shard_of.iter().enumerate() {
        if k != u32::MAX {
            ids[k as usize].push(a);
        }
    }
    if let Some(k) = ids.iter().position(|v| v.is_empty()) {
        let mut lowest: Vec<u32> = first.iter().copied().filter(|&c| c != u32::MAX).collect();
        lowest.sort_unstable();
        lowest.dedup();
        return Err(Error::Distributed(format!(
            "shard {k} of {count} gets no point (a point goes with its lowest camera, and {} \
             cameras are one's lowest): use fewer shards",
            lowest.len()
        )));
    }
    Ok(ids)
}

/// A part: [nc, np, no, cameras (WIRE_LEN each), constant bits per
/// camera, points (3 each), constant flag per point, index in the whole
/// problem per point, observations (camera, local point, x, y; one per
/// residual, a camera's repeats included), then the shared parameter
/// blocks: 0, or 1, the unknown of each camera parameter (nc × DIM), the
/// number of block starts and the starts; then 1 when an observation
/// behind its camera has residual 0 (COLMAP's rule), else 0].
fn encode_part<C: CameraModel>(problem: &Problem<C>, ids: &[usize]) -> Vec<f64> {
    let nc = problem.num_cameras();
    let observations: Vec<Vec<Observation>> = ids
        .iter()
        .map(|&a| problem.all_observations_of(a))
        .collect();
    let no: usize = observations.iter().map(Vec::len).sum();
    let mut v = Vec::with_capacity(3 + nc * (C::WIRE_LEN + 1) + ids.len() * 5 + no * 4);
    v.extend([nc as f64, ids.len() as f64, no as f64]);
    problem.cameras.iter().for_each(|c| c.to_wire(&mut v));
    v.extend(problem.fixed().iter().map(|&f| f as f64));
    ids.iter()
        .for_each(|&a| v.extend_from_slice(&problem.points[a]));
    v.extend(
        ids.iter()
            .map(|&a| f64::from(u8::from(problem.fixed_points()[a]))),
    );
    v.extend(ids.iter().map(|&a| a as f64));
    for (l, obs) in observations.iter().enumerate() {
        for o in obs {
            v.extend([o.camera as f64, l as f64, o.xy[0], o.xy[1]]);
        }
    }
    push_layout(&mut v, problem.layout());
    v.push(f64::from(u8::from(problem.zero_behind())));
    v
}

/// The shared parameter blocks: 0, or 1, the unknowns, the count of block
/// starts and the starts.
fn push_layout(v: &mut Vec<f64>, layout: Option<&crate::problem::Layout>) {
    match layout {
        None => v.push(0.0),
        Some(layout) => {
            v.push(1.0);
            v.extend(layout.unknowns().iter().map(|&u| f64::from(u)));
            v.push(layout.block_starts().len() as f64);
            v.extend(layout.block_starts().iter().map(|&b| f64::from(b)));
        }
    }
}

fn decode_part<C: CameraModel>(v: &[f64]) -> Result<(Problem<C>, Vec<u64>)> {
    let mut r = Cursor::new(v, "shard's part");
    let (nc, np, no) = (r.index()?, r.index()?, r.index()?);
    let cameras: Vec<C> = r
        .take(nc * C::WIRE_LEN)?
        .chunks_exact(C::WIRE_LEN)
        .map(C::from_wire)
        .collect();
    let fixed: Vec<u32> = r.take(nc)?.iter().map(|&f| f as u32).collect();
    let points: Vec<[f64; 3]> = r
        .take(3 * np)?
        .chunks_exact(3)
        .map(|x| [x[0], x[1], x[2]])
        .collect();
    let fixed_points: Vec<bool> = r.take(np)?.iter().map(|&f| f != 0.0).collect();
    let ids: Vec<u64> = r.take(np)?.iter().map(|&i| i as u64).collect();
    let mut observations = Vec::with_capacity(no);
    for o in r.take(4 * no)?.chunks_exact(4) {
        if !(o[0] >= 0.0 && o[0] < nc as f64 && o[1] >= 0.0 && o[1] < np as f64) {
            return Err(Error::Distributed(format!(
                "a shard's part names camera {} or point {} out of range",
                o[0], o[1]
            )));
        }
        observations.push(Observation {
            camera: o[0] as u32,
            point: o[1] as u32,
            xy: [o[2], o[3]],
        });
    }
    let layout = match r.one()? {
        0.0 => None,
        _ => {
            let unknown = r.take(nc * C::DIM)?.iter().map(|&u| u as u32).collect();
            let n = r.index()?;
            let starts = r.take(n)?.iter().map(|&b| b as u32).collect();
            Some(crate::problem::Layout::from_parts(unknown, starts)?)
        }
    };
    let zero_behind = r.one()? != 0.0;
    let mut problem = Problem::new(cameras, points, observations)?;
    problem.layout = layout;
    problem.set_zero_behind(zero_behind);
    for (k, &mask) in fixed.iter().enumerate() {
        for p in 0..C::DIM {
            if mask & (1 << p) != 0 {
                problem.fix(k, p)?;
            }
        }
    }
    for (a, &f) in fixed_points.iter().enumerate() {
        if f {
            problem.fix_point(a)?;
        }
    }
    Ok((problem, ids))
}

/// A shard of one camera model.
pub struct ShardOf<C: GaugeParams> {
    options: Options,
    file_index: Vec<u64>,
    /// The cameras the shard's observations see, ascending.
    touched: Vec<u32>,
    /// Before [`Op::Prepare`]: the problem and its pattern.
    pending: Option<(Box<Problem<C>>, Pattern)>,
    /// After it: the points in chunks.
    points: Option<Chunks<C, Box<Problem<C>>>>,
    _pool: Option<PoolLease>,
    gauge: Option<Gauge>,
    /// After [`Op::Restore`] the points are in the caller's frame: the
    /// solve is over.
    restored: bool,
    constant_points: Vec<(usize, [f64; 3])>,
    sums: CameraSums,
    dc: Vec<f64>,
}

impl<C: GaugeParams> ShardOf<C> {
    fn new(problem: Problem<C>, file_index: Vec<u64>, options: &Options) -> Result<Self> {
        options.validate()?;
        let nc = problem.num_cameras();
        let touched =
            crate::blocks::ascending_distinct(nc, problem.observations().iter().map(|o| o.camera));
        let pattern = Pattern::new(&problem);
        Ok(ShardOf {
            options: options.clone(),
            file_index,
            touched,
            pending: Some((Box::new(problem), pattern)),
            points: None,
            _pool: None,
            gauge: None,
            restored: false,
            constant_points: Vec::new(),
            sums: CameraSums::new(nc, C::DIM),
            dc: vec![0.0; nc * C::DIM],
        })
    }

    fn problem(&self) -> &Problem<C> {
        match (&self.points, &self.pending) {
            (Some(p), _) => &p.problem,
            (None, Some((p, _))) => p,
            (None, None) => unreachable!("a shard holds its problem, pending or in chunks"),
        }
    }

    fn handle(&mut self, request: &[f64]) -> Vec<f64> {
        let op = request.first().and_then(|&c| Op::from_code(c));
        let Some(op) = op else {
            return wire::message_reply(&Error::Distributed(format!(
                "unknown request {:?}",
                request.first()
            )));
        };
        let args = &request[1..];
        let prepared = self.points.is_some();
        if prepared == (op == Op::Prepare) && !matches!(op, Op::Info | Op::State) {
            return wire::message_reply(&Error::Distributed(format!(
                "request {op:?} {} the shard is prepared",
                if prepared { "after" } else { "before" }
            )));
        }
        if self.restored && !matches!(op, Op::Info | Op::State | Op::NonFinite) {
            return wire::message_reply(&Error::Distributed(format!(
                "request {op:?} after the solve ended (the points are restored)"
            )));
        }
        match self.answer(op, args) {
            Ok(reply) => reply,
            Err(e) => wire::message_reply(&e),
        }
    }

    fn answer(&mut self, op: Op, args: &[f64]) -> Result<Vec<f64>> {
        let dim = C::DIM;
        let mut r = Cursor::new(args, "request");
        match op {
            Op::Info => Ok(self.info()),
            Op::Prepare => self.prepare(&mut r),
            Op::SetState => {
                let nc = self.dc.len() / C::DIM;
                let cams: Vec<C> = r
                    .take(nc * C::WIRE_LEN)?
                    .chunks_exact(C::WIRE_LEN)
                    .map(C::from_wire)
                    .collect();
                let p = self.chunks();
                let np = p.problem.num_points();
                let xs = r.take(3 * np)?;
                p.problem.cameras.copy_from_slice(&cams);
                for (x, v) in p.problem.points.iter_mut().zip(xs.chunks_exact(3)) {
                    *x = [v[0], v[1], v[2]];
                }
                Ok(vec![OK])
            }
            Op::State => {
                let p = self.problem();
                let mut out = vec![OK];
                p.cameras.iter().for_each(|c| c.to_wire(&mut out));
                p.points.iter().for_each(|x| out.extend_from_slice(x));
                Ok(out)
            }
            Op::Evaluate => {
                let second_order = r.one()? != 0.0;
                let (sums, points) = (&mut self.sums, self.points.as_mut().unwrap());
                match points.evaluate(second_order, sums) {
                    Ok(cost) => {
                        let mut out = vec![OK, cost];
                        for &k in &self.touched {
                            let k = k as usize;
                            out.extend_from_slice(&sums.g[k * dim * dim..(k + 1) * dim * dim]);
                            out.extend_from_slice(&sums.g_diag_gn[k * dim..(k + 1) * dim]);
                            out.extend_from_slice(&sums.gc[k * dim..(k + 1) * dim]);
                        }
                        Ok(out)
                    }
                    Err(Error::BehindCamera { point, camera }) => {
                        Ok(vec![BEHIND, self.file_index[point] as f64, camera as f64])
                    }
                    Err(e) => Err(e),
                }
            }
            Op::Eliminate => {
                let lambda = r.one()?;
                let with_pairs = r.one()? != 0.0;
                let points = self.points.as_mut().unwrap();
                if !points.eliminate(lambda, with_pairs) {
                    return Ok(vec![INDEFINITE]);
                }
                let chunks = points.partials();
                let npairs = if with_pairs {
                    points.pattern.pairs.len()
                } else {
                    0
                };
                let mut out = Vec::with_capacity(
                    1 + self.touched.len() * (dim * dim + dim) + npairs * dim * dim,
                );
                out.push(OK);
                sum_per_camera(&mut out, &self.touched, dim * dim, chunks, |c| &c.s_diag);
                sum_per_camera(&mut out, &self.touched, dim, chunks, |c| &c.rhs);
                let dd = dim * dim;
                for p in 0..npairs {
                    let at = out.len();
                    out.resize(at + dd, 0.0);
                    for ch in chunks {
                        for (o, v) in out[at..].iter_mut().zip(&ch.s_pairs[p * dd..(p + 1) * dd]) {
                            *o += v;
                        }
                    }
                }
                Ok(out)
            }
            Op::Product => {
                let v = r.take(self.dc.len())?;
                let points = self.points.as_mut().unwrap();
                points.product(v);
                let mut out = vec![OK];
                sum_per_camera(&mut out, &self.touched, dim, points.partials(), |c| &c.prod);
                Ok(out)
            }
            Op::BackSubstitute => {
                let n = self.dc.len();
                self.dc.copy_from_slice(r.take(n)?);
                let mut dots = (0.0, 0.0, 0.0);
                self.points
                    .as_mut()
                    .unwrap()
                    .back_substitute(&self.dc, &mut dots);
                Ok(vec![OK, dots.0, dots.1, dots.2])
            }
            Op::Candidate => {
                let alpha = r.one()?;
                let n = self.dc.len();
                self.dc.copy_from_slice(r.take(n)?);
                let points = self.points.as_mut().unwrap();
                // As the driver forms them (`Chunks::retract`): the same
                // numbers.
                points.retract(&self.dc, alpha);
                Ok(vec![OK, points.candidate(alpha)])
            }
            Op::AccelerationRhs => {
                let h = r.one()?;
                let points = self.points.as_mut().unwrap();
                points.acceleration_rhs(&self.dc, h);
                let mut out = vec![OK];
                sum_per_camera(&mut out, &self.touched, dim, points.partials(), |c| &c.gc2);
                sum_per_camera(&mut out, &self.touched, dim, points.partials(), |c| &c.rhs2);
                Ok(out)
            }
            Op::AccelerationBackSubstitute => {
                let dc2 = r.take(self.dc.len())?;
                let mut norms = (0.0, 0.0);
                self.points
                    .as_mut()
                    .unwrap()
                    .acceleration_back_substitute(dc2, &mut norms);
                Ok(vec![OK, norms.0, norms.1])
            }
            Op::KeepAcceleration => {
                self.points.as_mut().unwrap().keep_acceleration();
                Ok(vec![OK])
            }
            Op::Accept => {
                self.points.as_mut().unwrap().accept();
                Ok(vec![OK])
            }
            Op::NonFinite => Ok(match first_non_finite(self.problem()) {
                Some((camera, point)) => {
                    vec![OK, 1.0, camera as f64, self.file_index[point] as f64]
                }
                None => vec![OK, 0.0, 0.0, 0.0],
            }),
            Op::Restore => {
                let gauge = self.gauge.take().expect("prepared");
                let p = &mut self.points.as_mut().unwrap().problem;
                gauge.restore_cameras(&mut p.cameras);
                gauge.restore_points(&mut p.points);
                for &(a, x) in &self.constant_points {
                    p.points[a] = x;
                }
                self.gauge = Some(gauge);
                self.restored = true;
                Ok(vec![OK, p.sum_squared_residuals().unwrap_or(f64::NAN)])
            }
        }
    }

    fn chunks(&mut self) -> &mut Chunks<C, Box<Problem<C>>> {
        self.points.as_mut().expect("prepared")
    }

    /// [OK, nc, np, no, free points, any constant point, cameras, constant
    /// bits per camera, the shared blocks (`push_layout`), observations per camera, touched cameras (count,
    /// ids), camera pairs (count, a b …)].
    fn info(&self) -> Vec<f64> {
        let p = self.problem();
        let nc = p.num_cameras();
        let pairs: &[(u32, u32)] = match (&self.points, &self.pending) {
            (Some(c), _) => &c.pattern.pairs,
            (None, Some((_, pattern))) => &pattern.pairs,
            (None, None) => &[],
        };
        let mut out =
            Vec::with_capacity(8 + nc * (C::WIRE_LEN + 2) + self.touched.len() + 2 * pairs.len());
        out.extend([
            OK,
            nc as f64,
            p.num_points() as f64,
            p.num_observations() as f64,
            p.fixed_points().iter().filter(|f| !**f).count() as f64,
            f64::from(u8::from(p.fixed_points().iter().any(|&f| f))),
        ]);
        p.cameras.iter().for_each(|c| c.to_wire(&mut out));
        out.extend(p.fixed().iter().map(|&f| f as f64));
        push_layout(&mut out, p.layout());
        let mut per_camera = vec![0u64; nc];
        for o in p.observations() {
            per_camera[o.camera as usize] += 1;
        }
        out.extend(per_camera.iter().map(|&n| n as f64));
        out.push(self.touched.len() as f64);
        out.extend(self.touched.iter().map(|&k| k as f64));
        out.push(pairs.len() as f64);
        for &(a, b) in pairs {
            out.extend([a as f64, b as f64]);
        }
        out
    }

    /// [with_pairs, any constant point, seen per camera]: chooses the
    /// driver's gauge from the same inputs, checks the points, moves into
    /// the normalised frame and builds the chunks. Replies [OK, Σ squared
    /// residuals in the caller's frame (NaN when a point is behind)].
    fn prepare(&mut self, r: &mut Cursor) -> Result<Vec<f64>> {
        let with_pairs = r.one()? != 0.0;
        let any_fixed_point = r.one()? != 0.0;
        let (mut problem, pattern) = self.pending.take().expect("not prepared");
        let nc = problem.num_cameras();
        let seen: Vec<bool> = match r.take(nc) {
            Ok(s) => s.iter().map(|&v| v != 0.0).collect(),
            Err(e) => {
                self.pending = Some((problem, pattern));
                return Err(e);
            }
        };
        let gauge = match Gauge::choose_from(
            &problem.cameras,
            problem.fixed(),
            &seen,
            any_fixed_point,
            self.options.gauge_axis,
        ) {
            Ok(g) => g,
            Err(e) => {
                self.pending = Some((problem, pattern));
                return Err(e);
            }
        };
        let ranges = problem.point_ranges();
        if let Some(a) = (0..problem.num_points())
            .find(|&a| !problem.fixed_points()[a] && ranges[a + 1] - ranges[a] < 2)
        {
            let n = ranges[a + 1] - ranges[a];
            let reply = vec![UNDERDETERMINED, self.file_index[a] as f64, n as f64];
            self.pending = Some((problem, pattern));
            return Ok(reply);
        }
        let fixed: Vec<u32> = problem
            .fixed()
            .iter()
            .zip(&gauge.fixed)
            .map(|(a, b)| a | b)
            .collect();
        let ssr = problem.sum_squared_residuals().unwrap_or(f64::NAN);
        self.constant_points = (0..problem.num_points())
            .filter(|&a| problem.fixed_points()[a])
            .map(|a| (a, problem.points[a]))
            .collect();
        gauge.normalise(&mut problem);
        let threads = self.options.resolved_threads();
        let pool = thread_pool(threads)?;
        let n = threads.min(problem.num_points()).max(1);
        let chunks = Chunk::split(&*problem, &pattern, n, with_pairs, None);
        self.points = Some(Chunks::new(
            std::sync::Arc::clone(&pool),
            pattern,
            chunks,
            fixed,
            self.options.loss,
            self.options.exact_hessian,
            problem,
        ));
        self._pool = Some(pool);
        self.gauge = Some(gauge);
        Ok(vec![OK, ssr])
    }
}

/// Appends, per camera of `touched`, the sum over `chunks` of its `n`
/// entries of the array `field` picks (n per camera).
fn sum_per_camera(
    out: &mut Vec<f64>,
    touched: &[u32],
    n: usize,
    chunks: &[Chunk],
    field: impl Fn(&Chunk) -> &Vec<f64>,
) {
    for &k in touched {
        let k = k as usize;
        let at = out.len();
        out.resize(at + n, 0.0);
        for ch in chunks {
            for (o, v) in out[at..].iter_mut().zip(&field(ch)[k * n..(k + 1) * n]) {
                *o += v;
            }
        }
    }
}
