//! What a solve reports: the figures of method.md §7 in both cost
//! conventions, why it stopped, where the time went, and every LM trial.
//! The field names are the JSON summary's and are kept stable.

use serde::Serialize;

/// Why the solver stopped, with the measured value and the threshold it
/// crossed.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Termination {
    /// `converged` (|ΔE| ≤ δ), `function_tolerance` (|ΔE| ≤ tol·E),
    /// `gradient_tolerance`, `max_iterations`, `damping_limit`, `interrupted`.
    pub reason: String,
    pub value: f64,
    pub threshold: f64,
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
    /// ‖Δ‖ of the LM step (before the geodesic correction) over all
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

/// What the initial values discarded (method.md §8, Appendix A).
#[derive(Clone, Debug, Default, Serialize, PartialEq)]
pub struct InitReport {
    /// How f was chosen from the decomposed K.
    pub focal_rule: String,
    /// Largest |skew| of K (pixels) over the frames, which the model drops.
    pub max_abs_skew_px: f64,
    /// Range of fy/fx over the frames; the model has aspect ratio 1.
    pub aspect_min: f64,
    pub aspect_max: f64,
    /// Tracks seen in fewer than two frames, skipped.
    pub skipped_single_view_tracks: usize,
    /// Tracks whose rays do not determine a point (parallel), skipped.
    pub skipped_untriangulable: usize,
    /// Triangulated points behind a camera that sees them, skipped.
    pub skipped_points_behind: usize,
    /// The input put the points behind the cameras; the mirror image
    /// X ↦ −X, t ↦ −t is reconstructed instead (it projects identically).
    pub mirrored: bool,
}

#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Summary {
    pub strategy: String,
    /// The robust loss (`none`, `huber:A`, …); costs are ½Σρ(‖ρ‖²) with it.
    pub loss: String,
    /// The solver of the reduced camera system: `dense` or `sparse`.
    pub linear_solver: String,
    pub threads: usize,
    pub num_cameras: usize,
    pub num_points: usize,
    pub num_observations: usize,
    /// 3N + (free camera parameters) after the gauge (15266 for the dinosaur).
    pub num_unknowns: usize,
    /// 2n − num_unknowns, the denominator of Eq. 33.
    pub dof: i64,
    pub f0: f64,
    pub gauge_axis: String,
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
    /// Accepted steps.
    pub iterations: usize,
    /// Factorisations of the reduced camera system (accepted and rejected).
    pub linear_solves: usize,
    pub termination: Termination,
    /// The stopping rule's measure between accepted iterations:
    /// `abs_change_E` (|ΔE| in units of E, the paper's rule) or
    /// `relative_change` (|ΔE|/E), and its threshold.
    pub stop_measure: String,
    pub stop_threshold: f64,
    pub seconds: Seconds,
    pub history: Vec<IterationRecord>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub initialisation: Option<InitReport>,
}

impl Summary {
    /// One line.
    pub fn brief(&self) -> String {
        format!(
            "{}: e {:.6} -> {:.6} px in {} iterations ({} solves), {} ({:.3e} vs {:.3e}), {:.3} s",
            self.strategy,
            self.initial_e_px,
            self.final_e_px,
            self.iterations,
            self.linear_solves,
            self.termination.reason,
            self.termination.value,
            self.termination.threshold,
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
            "  problem      {} cameras, {} points, {} observations, {} unknowns, dof {}",
            self.num_cameras, self.num_points, self.num_observations, self.num_unknowns, self.dof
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
        if self.gauge_axis == "none" {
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
            "  strategy     {}, loss {}, {} reduced camera system, {} threads",
            self.strategy, self.loss, self.linear_solver, self.threads
        );
        let _ = writeln!(
            out,
            "  e (Eq. 33)   {:.6} px -> {:.6} px",
            self.initial_e_px, self.final_e_px
        );
        let _ = writeln!(
            out,
            "  E (Eq. 4)    {:.10e} -> {:.10e}",
            self.initial_cost, self.final_cost
        );
        let label = if self.loss == "none" {
            "½Σρ² (px²)  "
        } else {
            "½Σloss (px²)"
        };
        let _ = writeln!(
            out,
            "  {label} {:.10e} -> {:.10e}{}",
            self.initial_cost_px2,
            self.final_cost_px2,
            if self.loss == "none" {
                String::new()
            } else {
                format!("  (loss {})", self.loss)
            }
        );
        let _ = writeln!(
            out,
            "  iterations   {} accepted, {} linear solves",
            self.iterations, self.linear_solves
        );
        let _ = writeln!(
            out,
            "  termination  {}: {:.6e} (threshold {:.6e})",
            self.termination.reason, self.termination.value, self.termination.threshold
        );
        let _ = writeln!(
            out,
            "  time         {:.4} s: evaluate {:.4}, schur {:.4}, solve {:.4}, update {:.4}",
            s.total, s.evaluate, s.schur, s.solve, s.update
        );
        out
    }
}
