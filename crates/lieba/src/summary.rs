//! What a solve reports: the figures of method.md §7 in both cost
//! conventions, why it stopped, where the time went, and every LM trial.
//! The field names are the JSON summary's and are kept stable.

use crate::init::InitReport;
use crate::loss::Loss;
use crate::options::{GaugeAxis, LinearSolver, Preconditioner, Strategy};
use crate::words::counted;
use serde::Serialize;

/// Why the solver stopped, with the measured value and the threshold it
/// crossed. In JSON `{"reason": …, "value": …, "threshold": …}`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Termination {
    /// The paper's rule: |ΔE| ≤ δ = n·ε²/f0², both in units of E (Sec. 6.4).
    Converged { change: f64, threshold: f64 },
    /// The default rule: |ΔE|/E ≤ `function_tolerance`.
    FunctionTolerance { change: f64, tolerance: f64 },
    /// `max_iterations` accepted steps were taken.
    MaxIterations { iterations: usize, max: usize },
    /// The damping grew beyond `max` without a step being accepted: no
    /// step lowers the cost (a stuck or already minimal problem).
    DampingLimit { damping: f64, max: f64 },
    /// The caller (a callback, Ctrl-C) stopped the solve after
    /// `iterations` accepted steps.
    Interrupted { iterations: usize },
}

impl Termination {
    /// The JSON's word for it.
    pub fn reason(&self) -> &'static str {
        match self {
            Termination::Converged { .. } => "converged",
            Termination::FunctionTolerance { .. } => "function_tolerance",
            Termination::MaxIterations { .. } => "max_iterations",
            Termination::DampingLimit { .. } => "damping_limit",
            Termination::Interrupted { .. } => "interrupted",
        }
    }

    /// The measured value that stopped the solve.
    pub fn value(&self) -> f64 {
        match *self {
            Termination::Converged { change, .. } => change,
            Termination::FunctionTolerance { change, .. } => change,
            Termination::MaxIterations { iterations, .. } => iterations as f64,
            Termination::DampingLimit { damping, .. } => damping,
            Termination::Interrupted { iterations } => iterations as f64,
        }
    }

    /// Why it stopped, for a person: the measure against its threshold, or
    /// for a count the count ("max_iterations: 10 accepted steps, the
    /// limit", "interrupted after 6 accepted steps"), where the JSON's
    /// value/threshold pair would read "6.000000e0 (threshold 0.000000e0)".
    pub fn describe(&self) -> String {
        match *self {
            Termination::MaxIterations { iterations, .. } => {
                format!(
                    "max_iterations: {}, the limit",
                    counted(iterations, "accepted step")
                )
            }
            Termination::Interrupted { iterations } => {
                format!("interrupted after {}", counted(iterations, "accepted step"))
            }
            _ => format!(
                "{}: {:.6e} (threshold {:.6e})",
                self.reason(),
                self.value(),
                self.threshold()
            ),
        }
    }

    /// The threshold it crossed (0 for an interruption).
    pub fn threshold(&self) -> f64 {
        match *self {
            Termination::Converged { threshold, .. } => threshold,
            Termination::FunctionTolerance { tolerance, .. } => tolerance,
            Termination::MaxIterations { max, .. } => max as f64,
            Termination::DampingLimit { max, .. } => max,
            Termination::Interrupted { .. } => 0.0,
        }
    }
}

impl Serialize for Termination {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        use serde::ser::SerializeStruct;
        let mut t = s.serialize_struct("Termination", 3)?;
        t.serialize_field("reason", self.reason())?;
        t.serialize_field("value", &self.value())?;
        t.serialize_field("threshold", &self.threshold())?;
        t.end()
    }
}

words! {
    /// The stopping rule's measure between accepted iterations.
    pub enum StopMeasure as "stop_measure" {
        /// |ΔE| in units of E (the paper's rule).
        AbsChangeE = "abs_change_E",
        /// |ΔE|/E (the default strategy's rule).
        RelativeChange = "relative_change",
    }
}

/// Wall-clock seconds per phase of the LM loop.
#[derive(Clone, Debug, Default, Serialize, PartialEq)]
pub struct Seconds {
    pub total: f64,
    /// Residuals, Jacobians and normal-equation blocks.
    pub evaluate: f64,
    /// Point elimination (Eq. 30) and assembly of the reduced system.
    pub schur: f64,
    /// Factorisation and solution of the reduced camera system.
    pub solve: f64,
    /// Back substitution (Eq. 31), the candidate on the manifold and its cost.
    pub update: f64,
}

/// One LM trial: accepted steps advance `iteration`, rejected ones repeat it.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct IterationRecord {
    pub iteration: usize,
    /// e of Eq. 33 at the candidate (`None` if the candidate was not valid:
    /// a point behind a camera or a failed factorisation).
    pub e_px: Option<f64>,
    /// E of Eq. 4 at the candidate.
    pub cost: Option<f64>,
    /// ½ Σ squared pixel residuals at the candidate.
    pub cost_px2: Option<f64>,
    /// The damping c (λ) this trial was solved with.
    pub damping: f64,
    /// ‖Δ‖ of the LM step (before the geodesic correction; times 2, 4, 8
    /// or 16 when the default strategy extrapolated it) over all
    /// unknowns, in the solver's normalised
    /// units (`None` for the initial state and failed factorisations).
    pub step_norm: Option<f64>,
    /// Iterations of the linear solver for this trial: conjugate-gradient
    /// steps for `iterative`, 1 for a factorisation, 0 when none was made.
    pub linear_iterations: usize,
    pub accepted: bool,
    /// Seconds since the solve began.
    pub seconds: f64,
}

#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Summary {
    pub strategy: Strategy,
    /// The robust loss (`none`, `huber:A`, …); costs are ½Σρ(‖ρ‖²) with it.
    pub loss: Loss,
    /// The solver the reduced camera system got: `dense`, `sparse` or
    /// `iterative` (never `auto`).
    pub linear_solver: LinearSolver,
    /// The iterative solver's preconditioner (`jacobi` or `chain`); null
    /// for a dense or sparse factorisation.
    pub preconditioner: Option<Preconditioner>,
    pub threads: usize,
    pub num_cameras: usize,
    pub num_points: usize,
    pub num_observations: usize,
    /// 3N + (free camera parameters) after the gauge (15266 for the dinosaur).
    pub num_unknowns: usize,
    /// 2n − num_unknowns, the denominator of Eq. 33.
    pub dof: i64,
    pub f0: f64,
    /// The axis of camera 2's held component, or `none` when no gauge was
    /// applied (never `auto`).
    pub gauge_axis: GaugeAxis,
    /// |s| of Eq. 27.
    pub gauge_scale: f64,
    /// The value of camera 2's fixed component (+1, or −1 when camera 2 lies
    /// on the negative side of the axis).
    pub gauge_fixed_value: f64,
    pub initial_cost: f64,
    pub final_cost: f64,
    pub initial_cost_px2: f64,
    pub final_cost_px2: f64,
    /// e of Eq. 33; NaN (null in JSON) when dof ≤ 0.
    pub initial_e_px: f64,
    pub final_e_px: f64,
    /// The root-mean-square reprojection error over the observations,
    /// sqrt(Σ‖ρ‖²/n) in pixels, the figure COLMAP and Ceres users compare
    /// (of the raw residuals, also with a robust loss).
    pub initial_rms_px: f64,
    pub final_rms_px: f64,
    /// Accepted steps.
    pub iterations: usize,
    /// Factorisations of the reduced camera system (accepted and rejected).
    pub linear_solves: usize,
    pub termination: Termination,
    /// The stopping rule's measure between accepted iterations:
    /// `abs_change_E` (|ΔE| in units of E, the paper's rule) or
    /// `relative_change` (|ΔE|/E), and its threshold.
    pub stop_measure: StopMeasure,
    pub stop_threshold: f64,
    pub seconds: Seconds,
    pub history: Vec<IterationRecord>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub initialisation: Option<InitReport>,
    /// What the input's setup held constant and why, one line each (a
    /// COLMAP model's principal points, constant images, …); set by the
    /// caller that made the problem.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub held: Vec<String>,
    /// What the user must be told, one line each, always present (empty
    /// when all is well): options this solve could not follow, and the
    /// doubts about its result ([`Summary::doubts`]).
    pub warnings: Vec<String>,
    /// How many of `warnings` (the last ones) are doubts about the result:
    /// a stop before the stopping rule was met, a fit far beyond pixel
    /// noise, focal lengths collapsing, points receding.
    #[serde(skip)]
    pub(crate) doubts: usize,
}

/// A figure in pixels with 6 decimals, or "undefined" for NaN (e without
/// redundancy), never Rust's "NaN".
fn px(v: f64) -> String {
    if v.is_nan() {
        "undefined".to_string()
    } else {
        format!("{v:.6}")
    }
}

/// What the LM iterations produced, for the summary.
pub(crate) struct Outcome {
    pub termination: Termination,
    pub history: Vec<IterationRecord>,
    pub iterations: usize,
    pub linear_solves: usize,
    /// ½Σρ² (px²) before and after.
    pub initial_cost: f64,
    pub cost: f64,
    pub seconds: Seconds,
    /// The solver the reduced camera system got.
    pub linear_solver: LinearSolver,
    /// The iterative solver's preconditioner, `None` for a factorisation.
    pub preconditioner: Option<Preconditioner>,
    /// Whether the cameras share parameters (the folded system).
    pub shared_parameters: bool,
    /// The stopping rule's measure and threshold.
    pub stop: (StopMeasure, f64),
}

/// The problem's figures that the summary reports beside the outcome.
pub(crate) struct Counts {
    pub threads: usize,
    pub num_cameras: usize,
    pub num_points: usize,
    pub num_observations: usize,
    pub num_unknowns: usize,
    pub dof: i64,
}

/// E of Eq. 4 (Σρ²/f0²) from the cost ½Σρ² in px².
pub(crate) fn big_e(cost: f64, f0: f64) -> f64 {
    2.0 * cost / (f0 * f0)
}

/// e = f0·sqrt(E/dof) with E = Σρ²/f0² (Eqs. 4, 33), from the cost ½Σρ²
/// in px²; NaN without redundancy.
pub(crate) fn e_of(cost: f64, dof: i64) -> f64 {
    if dof > 0 {
        (2.0 * cost / dof as f64).sqrt()
    } else {
        f64::NAN
    }
}

impl Summary {
    /// The summary of a solve with `options` under `gauge`.
    pub(crate) fn assemble(
        options: &crate::options::Options,
        gauge: &crate::gauge::Gauge,
        counts: Counts,
        outcome: Outcome,
        rms: (f64, f64),
    ) -> Summary {
        let f0 = options.f0;
        let mut ignored = Vec::new();
        if options.preconditioner != Preconditioner::Jacobi
            && outcome.preconditioner != Some(options.preconditioner)
        {
            let reason = if outcome.shared_parameters {
                "cameras that share parameters keep Schur–Jacobi over their parameter blocks"
                    .to_string()
            } else {
                format!(
                    "it preconditions the iterative solver, and the reduced camera system \
                     got the {} one (--linear-solver iterative to use it, on one machine)",
                    outcome.linear_solver
                )
            };
            ignored.push(format!(
                "preconditioner {} not used: {reason}",
                options.preconditioner
            ));
        }
        Summary {
            strategy: options.strategy,
            loss: options.loss,
            linear_solver: outcome.linear_solver,
            preconditioner: outcome.preconditioner,
            threads: counts.threads,
            num_cameras: counts.num_cameras,
            num_points: counts.num_points,
            num_observations: counts.num_observations,
            num_unknowns: counts.num_unknowns,
            dof: counts.dof,
            f0,
            gauge_axis: gauge.axis(),
            gauge_scale: gauge.scale,
            gauge_fixed_value: gauge.fixed_value,
            initial_cost: big_e(outcome.initial_cost, f0),
            final_cost: big_e(outcome.cost, f0),
            initial_cost_px2: outcome.initial_cost,
            final_cost_px2: outcome.cost,
            initial_e_px: e_of(outcome.initial_cost, counts.dof),
            final_e_px: e_of(outcome.cost, counts.dof),
            initial_rms_px: rms.0,
            final_rms_px: rms.1,
            iterations: outcome.iterations,
            linear_solves: outcome.linear_solves,
            termination: outcome.termination,
            stop_measure: outcome.stop.0,
            stop_threshold: outcome.stop.1,
            seconds: outcome.seconds,
            history: outcome.history,
            initialisation: None,
            held: Vec::new(),
            warnings: ignored,
            doubts: 0,
        }
    }

    /// What the user must be told about this solve (the JSON's `warnings`):
    /// options it could not follow, then the doubts about its result.
    pub fn warnings(&self) -> Vec<String> {
        self.warnings.clone()
    }

    /// The doubts about the result (the last [`Summary::doubts`] of the
    /// warnings): a front end that finds any says the solve did not succeed
    /// (the CLI's exit status 3) though it wrote what it reached.
    pub fn doubts(&self) -> &[String] {
        &self.warnings[self.warnings.len().saturating_sub(self.doubts)..]
    }

    /// Adds a warning that is not a doubt (before the doubts).
    pub(crate) fn note(&mut self, message: String) {
        let at = self.warnings.len().saturating_sub(self.doubts);
        self.warnings.insert(at, message);
    }

    /// Adds a doubt about the result (`verdict`'s).
    pub(crate) fn doubt(&mut self, message: String) {
        self.warnings.push(message);
        self.doubts += 1;
    }

    /// One line.
    pub fn brief(&self) -> String {
        format!(
            "{}: e {} -> {} px in {} ({}), {}, {:.3} s",
            self.strategy,
            px(self.initial_e_px),
            px(self.final_e_px),
            counted(self.iterations, "iteration"),
            counted(self.linear_solves, "solve"),
            self.termination.describe(),
            self.seconds.total
        )
    }

    /// A one-screen report.
    pub fn full(&self) -> String {
        let s = &self.seconds;
        let mut out = String::new();
        use std::fmt::Write;
        let _ = writeln!(out, "lieba summary");
        let _ = writeln!(
            out,
            "  problem      {}, {}, {}, {}, dof {}",
            counted(self.num_cameras, "camera"),
            counted(self.num_points, "point"),
            counted(self.num_observations, "observation"),
            counted(self.num_unknowns, "unknown"),
            self.dof
        );
        if let Some(init) = &self.initialisation {
            let _ = writeln!(
                out,
                "  initial K    {}; dropped skew up to {:.4} px, aspect fy/fx in [{:.6}, {:.6}]",
                init.focal_rule, init.max_abs_skew_px, init.aspect_min, init.aspect_max
            );
            let _ = writeln!(
                out,
                "  skipped      {} single-view tracks, {} untriangulable, {} behind a camera{}",
                init.skipped_single_view_tracks,
                init.skipped_untriangulable,
                init.skipped_points_behind,
                if init.mirrored {
                    "; input mirrored (X -> -X)"
                } else {
                    ""
                }
            );
        }
        for (i, line) in self.held.iter().enumerate() {
            let label = if i == 0 { "held" } else { "" };
            let _ = writeln!(out, "  {label:<12} {line}");
        }
        if self.gauge_axis == GaugeAxis::None {
            let _ = writeln!(
                out,
                "  gauge        none (the frame is free or fixed by constants), f0 = {}",
                self.f0
            );
        } else {
            let _ = writeln!(
                out,
                "  gauge        camera 1 held, camera 2's {} = {} (|s| = {:.6e}), f0 = {}",
                self.gauge_axis, self.gauge_fixed_value, self.gauge_scale, self.f0
            );
        }
        let _ = writeln!(
            out,
            "  strategy     {}, loss {}, {} reduced camera system{}, {}",
            self.strategy,
            self.loss,
            self.linear_solver,
            match self.preconditioner {
                Some(p) => format!(" ({p} preconditioner)"),
                None => String::new(),
            },
            counted(self.threads, "thread")
        );
        if self.dof > 0 {
            let _ = writeln!(
                out,
                "  e (Eq. 33)   {} px -> {} px",
                px(self.initial_e_px),
                px(self.final_e_px)
            );
        } else {
            let _ = writeln!(
                out,
                "  e (Eq. 33)   undefined: dof {} (no redundancy, so e has no denominator)",
                self.dof
            );
        }
        let _ = writeln!(
            out,
            "  RMS          {:.6} px -> {:.6} px",
            self.initial_rms_px, self.final_rms_px
        );
        let _ = writeln!(
            out,
            "  E (Eq. 4)    {:.10e} -> {:.10e}",
            self.initial_cost, self.final_cost
        );
        let label = if self.loss.is_trivial() {
            "½Σρ² (px²)  "
        } else {
            "½Σloss (px²)"
        };
        let _ = writeln!(
            out,
            "  {label} {:.10e} -> {:.10e}{}",
            self.initial_cost_px2,
            self.final_cost_px2,
            if self.loss.is_trivial() {
                String::new()
            } else {
                format!("  (loss {})", self.loss)
            }
        );
        let _ = writeln!(
            out,
            "  iterations   {} accepted, {}",
            self.iterations,
            counted(self.linear_solves, "linear solve")
        );
        let _ = writeln!(out, "  termination  {}", self.termination.describe());
        for (i, w) in self.doubts().iter().enumerate() {
            let label = if i == 0 { "doubts" } else { "" };
            let _ = writeln!(out, "  {label:<12} {w}");
        }
        let _ = writeln!(
            out,
            "  time         {:.4} s: evaluate {:.4}, schur {:.4}, solve {:.4}, update {:.4}",
            s.total, s.evaluate, s.schur, s.solve, s.update
        );
        out
    }
}

#[cfg(test)]
mod tests {
    use super::Termination;

    #[test]
    fn a_count_is_described_as_a_count_and_a_measure_against_its_threshold() {
        let t = Termination::Interrupted { iterations: 6 };
        assert_eq!(t.describe(), "interrupted after 6 accepted steps");
        let t = Termination::MaxIterations {
            iterations: 1,
            max: 1,
        };
        assert_eq!(t.describe(), "max_iterations: 1 accepted step, the limit");
        let t = Termination::FunctionTolerance {
            change: 2.5e-11,
            tolerance: 1e-10,
        };
        assert_eq!(
            t.describe(),
            "function_tolerance: 2.500000e-11 (threshold 1.000000e-10)"
        );
        // The JSON keeps its value/threshold pair for every reason.
        assert_eq!(Termination::Interrupted { iterations: 6 }.value(), 6.0);
    }
}
