//! The solver's options, defined once.
//!
//! [`Options`] is a plain struct with `Default` and [`Options::validate`].
//! [`SPECS`] lists every option a user can set, with its name (the Python
//! keyword), its CLI flag, its default and its help text; [`Options::set`]
//! sets one by name from a [`Value`]. The CLI builds its `solve` flags from
//! `SPECS` and the Python package passes its keyword arguments through
//! `Options::set`, so adding an option is one entry here, one arm in `set`
//! and its documentation.

use crate::error::{Error, Result};
use crate::loss::Loss;

words! {
    /// The LM variant (see `strategy.rs`).
    #[derive(Default)]
    pub enum Strategy as "strategy" {
        /// method.md §4 as the paper states it.
        Paper = "paper",
        /// Geodesic acceleration and gain-ratio damping.
        #[default]
        Default = "default",
    }
}

words! {
    /// Which component of camera 2's position is fixed to 1.
    #[derive(Default)]
    pub enum GaugeAxis as "gauge_axis" {
        /// The paper's camera: the paper's gauge on the axis of largest
        /// |R₁ᵀ(t₂ − t₁)| component. The BAL camera: no gauge (see gauge.rs).
        #[default]
        Auto = "auto",
        X = "x",
        Y = "y",
        Z = "z",
        /// No gauge fixing: nothing normalised, nothing held.
        None = "none",
    }
}

words! {
    /// Which solver of the reduced camera system.
    #[derive(Default)]
    pub enum LinearSolver as "linear_solver" {
        /// Dense up to 1500 unknowns (≈ 166 cameras of 9 parameters), or up
        /// to 2500 when more than half of the camera pairs are co-visible;
        /// beyond, sparse, or iterative when most pairs are co-visible.
        /// Cameras that share intrinsics: dense up to 1000 unknowns,
        /// iterative beyond.
        #[default]
        Auto = "auto",
        Dense = "dense",
        Sparse = "sparse",
        /// Preconditioned conjugate gradients, S applied matrix-free.
        Iterative = "iterative",
    }
}

words! {
    /// The preconditioner of the iterative solver's conjugate gradients
    /// (`linear::iterative`).
    #[derive(Default)]
    pub enum Preconditioner as "preconditioner" {
        /// Schur–Jacobi: the inverse of S's diagonal camera blocks.
        #[default]
        Jacobi = "jacobi",
        /// S's block tridiagonal part along a chain of the cameras by
        /// visibility, factored by block Cholesky: for long sequences and
        /// rings of cameras. Cameras that share parameters keep Schur–Jacobi
        /// over their parameter blocks; the distributed solve refuses it.
        Chain = "chain",
    }
}

words! {
    /// How the frame of a COLMAP model is fixed (COLMAP's
    /// `BundleAdjustmentGauge`), or lieba's own gauge (`gauge_axis`).
    #[derive(Default)]
    pub enum GaugeMethod as "gauge" {
        /// lieba's: `gauge_axis` (for COLMAP and BAL cameras `auto` leaves
        /// the frame free, as COLMAP does by default).
        #[default]
        Lieba = "lieba",
        /// COLMAP's TWO_CAMS_FROM_WORLD: one image's pose and one
        /// translation component of another's are held (io/colmap_problem.rs).
        TwoCamsFromWorld = "two-cams-from-world",
        /// COLMAP's THREE_POINTS: three 3-D points are held.
        ThreePoints = "three-points",
    }
}

/// What is refined, in the words of COLMAP's `BundleAdjustmentOptions`
/// (`refine_focal_length`, …). `None` in [`Options::refine`] means each
/// input's own default: COLMAP's for a COLMAP model (focal length, extra
/// parameters, poses, sensor_from_rig and points; not the principal
/// point), everything for the paper's and BAL's cameras.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Refine {
    pub focal_length: bool,
    pub principal_point: bool,
    pub extra_params: bool,
    pub poses: bool,
    pub sensor_from_rig: bool,
    pub points: bool,
}

impl Refine {
    /// The words of `refine`, in this order.
    pub const WORDS: &'static [&'static str] = &[
        "focal",
        "principal-point",
        "extra",
        "poses",
        "sensor-from-rig",
        "points",
    ];

    /// COLMAP's defaults.
    pub const COLMAP: Refine = Refine {
        focal_length: true,
        principal_point: false,
        extra_params: true,
        poses: true,
        sensor_from_rig: true,
        points: true,
    };

    /// Everything.
    pub const ALL: Refine = Refine {
        focal_length: true,
        principal_point: true,
        extra_params: true,
        poses: true,
        sensor_from_rig: true,
        points: true,
    };

    fn flags(&self) -> [bool; 6] {
        [
            self.focal_length,
            self.principal_point,
            self.extra_params,
            self.poses,
            self.sensor_from_rig,
            self.points,
        ]
    }

    /// `auto`, `none` or a comma-separated list of [`Refine::WORDS`].
    fn parse(text: &str) -> Result<Option<Refine>> {
        let text = text.trim();
        if text == "auto" {
            return Ok(None);
        }
        let mut on = [false; 6];
        if text != "none" && !text.is_empty() {
            for word in text.split(',').map(str::trim) {
                let k = Refine::WORDS
                    .iter()
                    .position(|w| *w == word)
                    .ok_or_else(|| {
                        Error::option(
                            "refine",
                            text,
                            format!(
                                "auto, none or a comma-separated list of {}",
                                Refine::WORDS.join(", ")
                            ),
                        )
                    })?;
                on[k] = true;
            }
        }
        Ok(Some(Refine {
            focal_length: on[0],
            principal_point: on[1],
            extra_params: on[2],
            poses: on[3],
            sensor_from_rig: on[4],
            points: on[5],
        }))
    }
}

impl std::fmt::Display for Refine {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let words: Vec<&str> = Refine::WORDS
            .iter()
            .zip(self.flags())
            .filter(|(_, on)| *on)
            .map(|(w, _)| *w)
            .collect();
        if words.is_empty() {
            f.write_str("none")
        } else {
            f.write_str(&words.join(","))
        }
    }
}

/// Solver options. `Options::default()` is lieba's default configuration.
#[derive(Clone, Debug)]
pub struct Options {
    pub strategy: Strategy,
    pub gauge_axis: GaugeAxis,
    /// ε of the paper's stopping rule: stop when |ΔE| ≤ δ = n·ε²/f0²
    /// (Sec. 6.4), n the number of observations. Pixels.
    pub epsilon_px: f64,
    /// The default strategy stops when |ΔE| ≤ function_tolerance · E.
    pub function_tolerance: f64,
    /// Scale constant f0 of Eq. 1, pixels.
    pub f0: f64,
    /// Upper bound on accepted iterations.
    pub max_iterations: usize,
    /// Worker threads; 0 = one per core. More than the machine has are
    /// capped at what it has, unless `threads_exact`.
    pub threads: usize,
    /// Start exactly `threads` threads even beyond the machine's cores
    /// (oversubscribed threads only wait on each other).
    pub threads_exact: bool,
    /// λ₀ (the paper's c = 0.0001).
    pub initial_damping: f64,
    /// Add the residual curvature Σ ρ·∇²ρ to the Gauss–Newton Hessian
    /// (the exact Hessian of ½Σρ²). Off by default; see strategy.rs for why.
    pub exact_hessian: bool,
    /// Geodesic acceleration in the default strategy (on by default; off
    /// leaves Gauss–Newton with gain-ratio damping).
    pub geodesic_acceleration: bool,
    /// Longer steps along an accepted step whose length grew, in the default
    /// strategy (on by default; see strategy.rs).
    pub step_extrapolation: bool,
    /// Robust loss (Ceres' definitions), applied with the Triggs correction.
    pub loss: Loss,
    /// Solver of the reduced camera system.
    pub linear_solver: LinearSolver,
    /// The iterative solver's preconditioner.
    pub preconditioner: Preconditioner,
    /// What is refined; `None`: the input's default ([`Refine`]).
    pub refine: Option<Refine>,
    /// Images whose pose is held (COLMAP image ids; for a BAL file the
    /// camera index).
    pub constant_images: Vec<u64>,
    /// COLMAP cameras whose intrinsics are held (camera ids).
    pub constant_cameras: Vec<u64>,
    /// 3-D points held (COLMAP point ids; for a BAL file the point index).
    pub constant_points: Vec<u64>,
    /// lieba's gauge or one of COLMAP's.
    pub gauge: GaugeMethod,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            strategy: Strategy::Default,
            gauge_axis: GaugeAxis::Auto,
            epsilon_px: 0.01,
            function_tolerance: 1e-10,
            f0: 600.0,
            max_iterations: 10_000,
            threads: 0,
            threads_exact: false,
            initial_damping: 1e-4,
            exact_hessian: false,
            geodesic_acceleration: true,
            step_extrapolation: true,
            loss: Loss::Trivial,
            linear_solver: LinearSolver::Auto,
            preconditioner: Preconditioner::Jacobi,
            refine: None,
            constant_images: Vec::new(),
            constant_cameras: Vec::new(),
            constant_points: Vec::new(),
            gauge: GaugeMethod::Lieba,
        }
    }
}

/// What kind of value an option takes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Kind {
    /// One of these words.
    Choice(&'static [&'static str]),
    /// A real number.
    Number,
    /// An integer ≥ 0.
    Count,
    /// On or off. On the CLI a flag that sets the option to `cli_sets`.
    Switch { cli_sets: bool },
    /// A robust loss: `none`, `huber:A`, `cauchy:A`, `soft_l1:A`.
    Loss,
    /// `auto`, `none` or a comma-separated list of these words.
    List(&'static [&'static str]),
    /// Comma-separated ids (integers ≥ 0); from Python also a list.
    Ids,
}

/// One option a user can set.
#[derive(Clone, Copy, Debug)]
pub struct Spec {
    /// The name: the Python keyword and the field of the error it gets.
    pub name: &'static str,
    /// The CLI's long flag, without the dashes.
    pub flag: &'static str,
    pub kind: Kind,
    /// The default, as the CLI would write it.
    pub default: &'static str,
    pub help: &'static str,
}

/// Every option, in the order the CLI's help lists them.
pub const SPECS: &[Spec] = &[
    Spec {
        name: "strategy",
        flag: "strategy",
        kind: Kind::Choice(Strategy::WORDS),
        default: "default",
        help: "paper = method.md §4 exactly; default = geodesic acceleration with gain-ratio damping",
    },
    Spec {
        name: "gauge_axis",
        flag: "gauge-axis",
        kind: Kind::Choice(GaugeAxis::WORDS),
        default: "auto",
        help: "axis of camera 2's position held by the gauge (Eq. 27); none = free gauge; auto = the \
               paper's gauge for the paper's camera, none for the BAL camera",
    },
    Spec {
        name: "epsilon",
        flag: "epsilon",
        kind: Kind::Number,
        default: "0.01",
        help: "ε of the paper's stopping rule |ΔE| ≤ n ε²/f0², pixels",
    },
    Spec {
        name: "function_tolerance",
        flag: "function-tolerance",
        kind: Kind::Number,
        default: "1e-10",
        help: "the default strategy stops when |ΔE|/E falls below this",
    },
    Spec {
        name: "f0",
        flag: "f0",
        kind: Kind::Number,
        default: "600",
        help: "scale constant f0 of the model (Eq. 1), pixels",
    },
    Spec {
        name: "max_iterations",
        flag: "max-iterations",
        kind: Kind::Count,
        default: "10000",
        help: "maximum accepted iterations",
    },
    Spec {
        name: "threads",
        flag: "threads",
        kind: Kind::Count,
        default: "0",
        help: "worker threads (0 = one per core); results are bit-for-bit repeatable for a given count",
    },
    Spec {
        name: "threads_exact",
        flag: "threads-exact",
        kind: Kind::Switch { cli_sets: true },
        default: "false",
        help: "start exactly the threads asked for, even beyond the machine's cores (otherwise \
               capped at them, with a warning)",
    },
    Spec {
        name: "initial_damping",
        flag: "initial-damping",
        kind: Kind::Number,
        default: "1e-4",
        help: "initial LM damping λ₀ (the paper's c)",
    },
    Spec {
        name: "exact_hessian",
        flag: "exact-hessian",
        kind: Kind::Switch { cli_sets: true },
        default: "false",
        help: "add the residual curvature to the Gauss–Newton Hessian (the exact Hessian)",
    },
    Spec {
        name: "geodesic_acceleration",
        flag: "no-acceleration",
        kind: Kind::Switch { cli_sets: false },
        default: "true",
        help: "geodesic acceleration in the default strategy is on unless this says off (the CLI's \
               --no-acceleration)",
    },
    Spec {
        name: "step_extrapolation",
        flag: "no-extrapolation",
        kind: Kind::Switch { cli_sets: false },
        default: "true",
        help: "the default strategy tries 2Δ, 4Δ, … up to 16Δ after an accepted step that grew, \
               unless this says off (the CLI's --no-extrapolation)",
    },
    Spec {
        name: "loss",
        flag: "loss",
        kind: Kind::Loss,
        default: "none",
        help: "robust loss with Ceres' definitions: none, huber:A, cauchy:A, soft_l1:A (A in pixels)",
    },
    Spec {
        name: "linear_solver",
        flag: "linear-solver",
        kind: Kind::Choice(LinearSolver::WORDS),
        default: "auto",
        help: "solver of the reduced camera system: auto (by size), dense, sparse (faer's Cholesky, \
               symbolic analysis once) or iterative (Schur–Jacobi preconditioned CG)",
    },
    Spec {
        name: "preconditioner",
        flag: "preconditioner",
        kind: Kind::Choice(Preconditioner::WORDS),
        default: "jacobi",
        help: "preconditioner of the iterative solver's CG: jacobi (Schur–Jacobi, S's diagonal \
               blocks) or chain (S's block tridiagonal part along a chain of the cameras by \
               visibility: for long sequences and rings)",
    },
    Spec {
        name: "refine",
        flag: "refine",
        kind: Kind::List(Refine::WORDS),
        default: "auto",
        help: "what is refined, as COLMAP's BundleAdjustmentOptions: a comma list of focal, \
               principal-point, extra, poses, sensor-from-rig, points; none; or auto = COLMAP's \
               defaults for a COLMAP model (all but principal-point), everything otherwise",
    },
    Spec {
        name: "constant_images",
        flag: "constant-images",
        kind: Kind::Ids,
        default: "",
        help: "ids of images whose pose is held (a BAL file: camera indices)",
    },
    Spec {
        name: "constant_cameras",
        flag: "constant-cameras",
        kind: Kind::Ids,
        default: "",
        help: "ids of COLMAP cameras whose intrinsics are held",
    },
    Spec {
        name: "constant_points",
        flag: "constant-points",
        kind: Kind::Ids,
        default: "",
        help: "ids of 3-D points held (a BAL file: point indices)",
    },
    Spec {
        name: "gauge",
        flag: "gauge",
        kind: Kind::Choice(GaugeMethod::WORDS),
        default: "lieba",
        help: "how the frame is fixed: lieba (--gauge-axis), or COLMAP's two-cams-from-world or \
               three-points",
    },
];

/// The spec of the option `name`.
pub fn spec(name: &str) -> Option<&'static Spec> {
    SPECS.iter().find(|s| s.name == name)
}

/// A value given for an option: from the CLI always `Text`, from Python
/// whatever the caller passed.
#[derive(Clone, Debug, PartialEq)]
pub enum Value {
    Bool(bool),
    Int(i64),
    Float(f64),
    Text(String),
    /// Python's `None`: the option's default.
    Unset,
}

impl std::fmt::Display for Value {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Value::Bool(b) => write!(f, "{b}"),
            Value::Int(i) => write!(f, "{i}"),
            Value::Float(x) => write!(f, "{x}"),
            Value::Text(s) => f.write_str(s),
            Value::Unset => f.write_str("None"),
        }
    }
}

impl Options {
    /// Sets the option `name` (a [`Spec::name`]) from `value`; `Unset`
    /// restores its default. Ranges are checked by [`Options::validate`].
    pub fn set(&mut self, name: &str, value: Value) -> Result<()> {
        let spec = spec(name).ok_or_else(|| Error::UnknownOption {
            name: name.to_string(),
            known: crate::words::one_of(&SPECS.iter().map(|s| s.name).collect::<Vec<_>>()),
        })?;
        let value = match value {
            Value::Unset => Value::Text(spec.default.to_string()),
            v => v,
        };
        let n = spec.name;
        match n {
            "strategy" => self.strategy = word(n, &value)?.parse()?,
            "gauge_axis" => self.gauge_axis = word(n, &value)?.parse()?,
            "linear_solver" => self.linear_solver = word(n, &value)?.parse()?,
            "preconditioner" => self.preconditioner = word(n, &value)?.parse()?,
            "loss" => self.loss = word(n, &value)?.parse()?,
            "epsilon" => self.epsilon_px = number(n, &value)?,
            "function_tolerance" => self.function_tolerance = number(n, &value)?,
            "f0" => self.f0 = number(n, &value)?,
            "initial_damping" => self.initial_damping = number(n, &value)?,
            "max_iterations" => self.max_iterations = count(n, &value)?,
            "threads" => self.threads = count(n, &value)?,
            "threads_exact" => self.threads_exact = switch(n, &value)?,
            "exact_hessian" => self.exact_hessian = switch(n, &value)?,
            "geodesic_acceleration" => self.geodesic_acceleration = switch(n, &value)?,
            "step_extrapolation" => self.step_extrapolation = switch(n, &value)?,
            "refine" => self.refine = Refine::parse(word(n, &value)?)?,
            "constant_images" => self.constant_images = ids(n, &value)?,
            "constant_cameras" => self.constant_cameras = ids(n, &value)?,
            "constant_points" => self.constant_points = ids(n, &value)?,
            "gauge" => self.gauge = word(n, &value)?.parse()?,
            _ => unreachable!("every spec has its arm (tested)"),
        }
        Ok(())
    }

    /// The defaults with `pairs` set in order, validated.
    pub fn from_pairs<'a>(pairs: impl IntoIterator<Item = (&'a str, Value)>) -> Result<Options> {
        let mut options = Options::default();
        for (name, value) in pairs {
            options.set(name, value)?;
        }
        options.validate()?;
        Ok(options)
    }

    /// Says what is wrong with the options, if anything.
    pub fn validate(&self) -> Result<()> {
        let at_least_zero = |name, v: f64| {
            if v >= 0.0 && v.is_finite() {
                Ok(())
            } else {
                Err(Error::option(name, v, "a finite number ≥ 0"))
            }
        };
        let positive = |name, v: f64| {
            if v > 0.0 && v.is_finite() {
                Ok(())
            } else {
                Err(Error::option(name, v, "a finite number > 0"))
            }
        };
        at_least_zero("epsilon", self.epsilon_px)?;
        positive("f0", self.f0)?;
        at_least_zero("function_tolerance", self.function_tolerance)?;
        positive("initial_damping", self.initial_damping)?;
        if self.exact_hessian && !self.loss.is_trivial() {
            return Err(Error::Conflict {
                first: "exact_hessian",
                second: "loss",
                reason: format!(
                    "the exact Hessian is not available with the robust loss {}",
                    self.loss
                ),
            });
        }
        if self.gauge != GaugeMethod::Lieba
            && !matches!(self.gauge_axis, GaugeAxis::Auto | GaugeAxis::None)
        {
            return Err(Error::Conflict {
                first: "gauge",
                second: "gauge_axis",
                reason: format!(
                    "COLMAP's gauge {} and lieba's gauge on axis {} both fix the frame; choose one",
                    self.gauge.word(),
                    self.gauge_axis.word()
                ),
            });
        }
        if self.threads > 1024 {
            return Err(Error::option("threads", self.threads, "at most 1024"));
        }
        Ok(())
    }

    /// The first of the options that only a COLMAP model's setup reads
    /// (`refine`, `constant_*`, `gauge`) when it is set, for the inputs
    /// that would ignore it (their parameters are held with `fix`).
    pub fn colmap_only_set(&self) -> Option<&'static str> {
        [
            ("refine", self.refine.is_some()),
            ("constant_images", !self.constant_images.is_empty()),
            ("constant_cameras", !self.constant_cameras.is_empty()),
            ("constant_points", !self.constant_points.is_empty()),
            ("gauge", self.gauge != GaugeMethod::Lieba),
        ]
        .into_iter()
        .find(|(_, on)| *on)
        .map(|(name, _)| name)
    }

    /// The worker threads to start: `threads`, one per core for 0, and at
    /// most one per core unless `threads_exact`.
    pub fn resolved_threads(&self) -> usize {
        let cores = cores();
        match self.threads {
            0 => cores,
            n if n > cores && !self.threads_exact => cores,
            n => n,
        }
    }

    /// What to tell the user about the threads, if anything: more were asked
    /// for than the machine has (they would only wait on each other: 1000
    /// threads on 2 cores made a 1.4 s solve take 61 s and 846 MB).
    pub fn threads_warning(&self) -> Option<String> {
        let cores = cores();
        (self.threads > cores && !self.threads_exact).then(|| {
            format!(
                "threads {}: this machine has {cores} cores; using {cores} (threads_exact to \
                 insist)",
                self.threads
            )
        })
    }
}

/// The machine's available parallelism.
fn cores() -> usize {
    std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
}

fn word<'v>(name: &'static str, v: &'v Value) -> Result<&'v str> {
    match v {
        Value::Text(s) => Ok(s),
        other => Err(Error::option(name, other, "a string")),
    }
}

fn number(name: &'static str, v: &Value) -> Result<f64> {
    match v {
        Value::Float(x) => Ok(*x),
        Value::Int(i) => Ok(*i as f64),
        Value::Text(s) => s
            .trim()
            .parse()
            .map_err(|_| Error::option(name, s, "a number")),
        other => Err(Error::option(name, other, "a number")),
    }
}

fn count(name: &'static str, v: &Value) -> Result<usize> {
    let bad = || Error::option(name, v, "an integer ≥ 0");
    match v {
        Value::Int(i) => usize::try_from(*i).map_err(|_| bad()),
        Value::Text(s) => s.trim().parse().map_err(|_| bad()),
        _ => Err(bad()),
    }
}

/// Comma-separated integers ≥ 0 (an empty text: none).
fn ids(name: &'static str, v: &Value) -> Result<Vec<u64>> {
    let bad = || Error::option(name, v, "comma-separated integers ≥ 0");
    match v {
        Value::Int(i) => Ok(vec![u64::try_from(*i).map_err(|_| bad())?]),
        Value::Text(s) if s.trim().is_empty() => Ok(Vec::new()),
        Value::Text(s) => s
            .split(',')
            .map(|t| t.trim().parse::<u64>().map_err(|_| bad()))
            .collect(),
        _ => Err(bad()),
    }
}

fn switch(name: &'static str, v: &Value) -> Result<bool> {
    match v {
        Value::Bool(b) => Ok(*b),
        Value::Text(s) if s == "true" => Ok(true),
        Value::Text(s) if s == "false" => Ok(false),
        other => Err(Error::option(name, other, "true or false")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_spec_sets_and_its_default_is_the_default() {
        let defaults = format!("{:?}", Options::default());
        for s in SPECS {
            let mut o = Options::default();
            o.set(s.name, Value::Text(s.default.into())).unwrap();
            assert_eq!(format!("{o:?}"), defaults, "{}", s.name);
            o.set(s.name, Value::Unset).unwrap();
            assert_eq!(format!("{o:?}"), defaults, "{}", s.name);
        }
    }

    #[test]
    fn values_of_every_kind() {
        let o = Options::from_pairs([
            ("strategy", Value::Text("paper".into())),
            ("gauge_axis", Value::Text("y".into())),
            ("epsilon", Value::Float(0.5)),
            ("f0", Value::Int(500)),
            ("max_iterations", Value::Int(7)),
            ("threads", Value::Text("2".into())),
            ("geodesic_acceleration", Value::Bool(false)),
            ("loss", Value::Text("huber:2".into())),
            ("linear_solver", Value::Text("iterative".into())),
        ])
        .unwrap();
        assert_eq!(o.strategy, Strategy::Paper);
        assert_eq!(o.gauge_axis, GaugeAxis::Y);
        assert_eq!((o.epsilon_px, o.f0), (0.5, 500.0));
        assert_eq!((o.max_iterations, o.threads), (7, 2));
        assert!(!o.geodesic_acceleration);
        assert_eq!(o.loss, Loss::Huber(2.0));
        assert_eq!(o.linear_solver, LinearSolver::Iterative);
    }

    #[test]
    fn bad_values_name_the_option() {
        let e = |name: &str, v: Value| Options::from_pairs([(name, v)]).unwrap_err().to_string();
        assert_eq!(
            e("strategy", Value::Text("fast".into())),
            "strategy 'fast': expected paper or default"
        );
        assert_eq!(
            e("threads", Value::Int(-1)),
            "threads '-1': expected an integer ≥ 0"
        );
        assert_eq!(
            e("epsilon", Value::Float(f64::NAN)),
            "epsilon 'NaN': expected a finite number ≥ 0"
        );
        assert_eq!(
            e("f0", Value::Text("wide".into())),
            "f0 'wide': expected a number"
        );
        assert!(e("speed", Value::Int(1)).starts_with("unknown option 'speed'"));
        assert!(matches!(
            Options::from_pairs([
                ("exact_hessian", Value::Bool(true)),
                ("loss", Value::Text("cauchy:1".into()))
            ]),
            Err(Error::Conflict { .. })
        ));
    }
}
