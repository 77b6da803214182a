//! Damping and stopping: one [`StepRule`] per LM variant, so that the
//! minimizer (lm.rs) is written once and a third variant is one new type.
//!
//! * [`Paper`] (`paper`) — method.md §4 exactly: H Gauss–Newton,
//!   λ₀ = 1e-4, λ ← 10λ on Ẽ > E, accept otherwise and λ ← λ/10, stop when
//!   |Ẽ − E| ≤ δ with δ = n·ε²/f0² (Sec. 6.4).
//! * [`Nielsen`] (`default`) — the same linear algebra with three
//!   changes; (1) and (2) are aimed at why the paper's rule creeps on the
//!   dinosaur. That problem has a long, curved,
//!   nearly flat valley: its cameras circle a turntable with their optical
//!   axes nearly through one point, which is close to a critical motion for
//!   varying focal lengths, and with all 9 parameters free the focal lengths,
//!   principal points and poses trade off along it (between the paper's
//!   stopping point and the minimum camera 1's f changes from 2719 to about
//!   1100 px). A straight Gauss–Newton step leaves the curved floor, so only
//!   about half of each predicted decrease is realised and tiny steps
//!   follow one another for thousands of iterations.
//!   (1) Geodesic acceleration (Transtrum & Sethna 2012): after solving for
//!   Δ, the second directional derivative of the residuals along Δ,
//!   r_vv ≈ (2/h)[(r(x + hΔ) − r(x))/h − JΔ] with h = 0.1, gives the
//!   correction Δ₂ = −(H + λD)⁻¹ Jᵀ r_vv with the factorisation already
//!   made (one more residual pass and two triangular solves); the step
//!   Δ + ½Δ₂ bends along the valley. It is kept while 2‖Δ₂‖/‖Δ‖ ≤ 0.75,
//!   and beyond that the plain Δ is tried instead.
//!   (2) Damping by the gain ratio ρ = actual / predicted decrease
//!   (Nielsen 1999): λ ← λ·max(1/3, 1 − (2ρ − 1)³) after a success,
//!   λ ← λ·ν, ν ← 2ν after a failure, instead of factors of 10, which
//!   wastes a solve on almost every paper iteration.
//!   (3) Extrapolation along an accepted step whose length grew (aimed at
//!   ladybug, not the dinosaur): the candidates at 2Δ, 4Δ, … (up to 16Δ)
//!   are tried while the cost keeps falling, and the last one that lowered
//!   it is taken ([`Extrapolation`]; Δ is the step as accepted, so with the
//!   geodesic correction this lengthens the chord Δ + ½Δ₂, not the curve).
//!   This is for points that run off towards infinity: on ladybug a few
//!   points are seen with almost no parallax and the cost falls as they
//!   recede. Along the ray their block E_α has almost no curvature, so the
//!   damping λ·diag(E_α) alone limits the step: each step grows as λ falls
//!   (by Nielsen's factor, 0.79 at the ρ ≈ 0.8 these steps have) and the cost
//!   creeps. Each longer candidate costs one projection pass and no
//!   factorisation; after the first that is not lower, the candidate of the
//!   last good multiple is formed again (locally only the points move; a
//!   distributed solve sends one more candidate request). An extrapolation
//!   is tried only when ‖Δ‖ grew from the last accepted step's, and after k
//!   fruitless ones in a row the next 2^(k−1) − 1 chances (at most 63) are
//!   let pass, so where the steps converge (dubrovnik, whose steps shrink)
//!   nothing is tried and where they wander (the dinosaur's curved valley,
//!   where a longer step never helps) little is: 6 extrapolations in its
//!   127 iterations. On ladybug the cost Ceres stops at is reached after 17
//!   accepted steps instead of 26 (BENCHMARKS.md, round 5). λ is updated
//!   from the gain ratio of Δ itself. `step_extrapolation: false`
//!   (`--no-extrapolation`) turns it off.
//!
//!   With all three, the default strategy stops at the minimum itself:
//!   |ΔE|/E ≤ `function_tolerance` (1e-10).
//!   On the dinosaur it needs 127 iterations (138 solves) where the paper's
//!   rule stops after 149 at a higher error (and needs 3713 to converge),
//!   and plain Gauss–Newton with the same damping (`geodesic_acceleration:
//!   false`) needs 1657. The exact Hessian (`exact_hessian`, the residual
//!   curvature added to the blocks) is available but slower there (848
//!   iterations with acceleration, 5054 without): along the valley it has
//!   negative curvature, which keeps λ up. BENCHMARKS.md has the commands.

use crate::options::{Options, Strategy};
use crate::summary::{StopMeasure, Termination};

/// How one LM variant damps, accepts and stops. Costs are ½Σρ² in px².
pub(crate) trait StepRule: Send {
    /// Whether the step Δ gets the geodesic correction (Transtrum & Sethna).
    fn accelerates(&self) -> bool;
    /// Whether an accepted step may be lengthened ([`Extrapolation`]).
    fn extrapolates(&self) -> bool {
        false
    }
    /// Whether the candidate's cost `candidate` is accepted against `cost`.
    fn accepts(&self, candidate: f64, cost: f64) -> bool;
    /// The damping after an accepted trial that was solved with `lambda`;
    /// `predicted` is the decrease the (unaccelerated) model predicted.
    fn after_success(&mut self, lambda: f64, cost: f64, candidate: f64, predicted: f64) -> f64;
    /// The damping after a rejected trial.
    fn after_failure(&mut self, lambda: f64) -> f64;
    /// Whether to stop after an accepted step from `old` to `new`.
    fn stop(&self, old: f64, new: f64) -> Option<Termination>;
    /// What `stop` measures, and its threshold, for the summary.
    fn stop_measure(&self) -> (StopMeasure, f64);
}

/// The rule of `options.strategy` for a problem of `n` observations.
pub(crate) fn rule(options: &Options, n: usize) -> Box<dyn StepRule> {
    match options.strategy {
        Strategy::Paper => Box::new(Paper {
            delta: paper_threshold(n, options.epsilon_px, options.f0),
            f0: options.f0,
        }),
        Strategy::Default => Box::new(Nielsen {
            nu: 2.0,
            tolerance: options.function_tolerance,
            acceleration: options.geodesic_acceleration,
            extrapolation: options.step_extrapolation,
        }),
    }
}

/// The longest extrapolated step, in multiples of the accepted Δ.
pub(crate) const MAX_EXTRAPOLATION: f64 = 16.0;

/// When an accepted step is lengthened (the default strategy's (3)): when
/// its ‖Δ‖ grew from the last accepted step's, unless the last tries found
/// nothing (after k fruitless tries in a row, 2^(k−1) − 1 such chances are
/// let pass: 0, 1, 3, 7, … up to 63).
pub(crate) struct Extrapolation {
    enabled: bool,
    last_norm: f64,
    /// Chances still to let pass.
    wait: u32,
    /// Fruitless tries in a row (at most 6).
    fruitless: u32,
}

impl Extrapolation {
    pub(crate) fn new(enabled: bool) -> Self {
        Extrapolation {
            enabled,
            last_norm: f64::INFINITY,
            wait: 0,
            fruitless: 0,
        }
    }

    /// Whether to try longer steps after accepting one of length `norm`.
    pub(crate) fn tries(&mut self, norm: f64) -> bool {
        let grew = norm > self.last_norm;
        self.last_norm = norm;
        if !(self.enabled && grew) {
            return false;
        }
        if self.wait > 0 {
            self.wait -= 1;
            return false;
        }
        true
    }

    /// What the try found: a lower cost at a longer step, or nothing.
    pub(crate) fn found(&mut self, longer: bool) {
        if longer {
            self.fruitless = 0;
            self.wait = 0;
        } else {
            self.wait = (1 << self.fruitless) - 1;
            self.fruitless = (self.fruitless + 1).min(6);
        }
    }
}

/// δ = n·ε²/f0² of Sec. 6.4, in units of E (Eq. 4).
pub(crate) fn paper_threshold(n: usize, epsilon_px: f64, f0: f64) -> f64 {
    n as f64 * epsilon_px.powi(2) / (f0 * f0)
}

/// method.md §4.
pub(crate) struct Paper {
    /// δ in units of E.
    delta: f64,
    f0: f64,
}

impl StepRule for Paper {
    fn accelerates(&self) -> bool {
        false
    }

    /// Step 5 rejects only Ẽ > E.
    fn accepts(&self, candidate: f64, cost: f64) -> bool {
        candidate <= cost
    }

    fn after_success(&mut self, lambda: f64, _: f64, _: f64, _: f64) -> f64 {
        lambda / 10.0
    }

    fn after_failure(&mut self, lambda: f64) -> f64 {
        lambda * 10.0
    }

    /// |Ẽ − E| ≤ δ, both in units of E.
    fn stop(&self, old: f64, new: f64) -> Option<Termination> {
        let change = crate::summary::big_e((old - new).abs(), self.f0);
        (change <= self.delta).then_some(Termination::Converged {
            change,
            threshold: self.delta,
        })
    }

    fn stop_measure(&self) -> (StopMeasure, f64) {
        (StopMeasure::AbsChangeE, self.delta)
    }
}

/// Gain-ratio damping with geodesic acceleration and the extrapolation of
/// steps that grew, lieba's default.
pub(crate) struct Nielsen {
    /// The growth factor after a failure, doubled at each failure in a row.
    nu: f64,
    tolerance: f64,
    acceleration: bool,
    extrapolation: bool,
}

impl StepRule for Nielsen {
    fn accelerates(&self) -> bool {
        self.acceleration
    }

    fn extrapolates(&self) -> bool {
        self.extrapolation
    }

    fn accepts(&self, candidate: f64, cost: f64) -> bool {
        candidate < cost
    }

    fn after_success(&mut self, lambda: f64, cost: f64, candidate: f64, predicted: f64) -> f64 {
        let rho = if predicted > 0.0 {
            (cost - candidate) / predicted
        } else {
            1.0
        };
        self.nu = 2.0;
        lambda * (1.0 - (2.0 * rho - 1.0).powi(3)).max(1.0 / 3.0)
    }

    fn after_failure(&mut self, lambda: f64) -> f64 {
        let next = lambda * self.nu;
        self.nu *= 2.0;
        next
    }

    /// |ΔE|/E ≤ tolerance.
    fn stop(&self, old: f64, new: f64) -> Option<Termination> {
        let change = (old - new).abs() / old.max(f64::MIN_POSITIVE);
        (change <= self.tolerance).then_some(Termination::FunctionTolerance {
            change,
            tolerance: self.tolerance,
        })
    }

    fn stop_measure(&self) -> (StopMeasure, f64) {
        (StopMeasure::RelativeChange, self.tolerance)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_damps_by_ten_and_accepts_equal_cost() {
        let mut p = rule(
            &Options {
                strategy: Strategy::Paper,
                ..Options::default()
            },
            100,
        );
        assert!(!p.accelerates());
        assert!(p.accepts(1.0, 1.0) && !p.accepts(1.0 + 1e-12, 1.0));
        assert_eq!(p.after_success(1e-4, 2.0, 1.0, 1.0), 1e-5);
        assert_eq!(p.after_failure(1e-4), 1e-3);
        // δ = n ε²/f0² = 100 · 1e-4 / 360000 in units of E = 2·cost/f0².
        let delta = 100.0 * 1e-4 / 360_000.0;
        assert_eq!(p.stop_measure(), (StopMeasure::AbsChangeE, delta));
        let just_below = 0.5 * delta * 360_000.0 * 0.999;
        assert!(p.stop(10.0, 10.0 - just_below).is_some());
        assert!(p.stop(10.0, 10.0 - 2.0 * just_below).is_none());
    }

    #[test]
    fn nielsen_follows_the_gain_ratio() {
        let mut r = rule(&Options::default(), 100);
        assert!(r.accelerates());
        assert!(!r.accepts(1.0, 1.0));
        // ρ = 1 (the model was exact): λ/3. ρ = 0.5: unchanged. ρ → 0: ×2.
        assert!((r.after_success(3.0, 2.0, 1.0, 1.0) - 1.0).abs() < 1e-15);
        assert_eq!(r.after_success(3.0, 2.0, 1.5, 1.0), 3.0);
        assert_eq!(r.after_success(3.0, 2.0, 2.0 - 1e-300, 1.0), 6.0);
        // Failures in a row: ×2, ×4, ×8; a success resets ν.
        assert_eq!(r.after_failure(1.0), 2.0);
        assert_eq!(r.after_failure(1.0), 4.0);
        assert_eq!(r.after_failure(1.0), 8.0);
        r.after_success(1.0, 2.0, 1.0, 1.0);
        assert_eq!(r.after_failure(1.0), 2.0);
        assert!(r.stop(1.0, 1.0 - 1e-11).is_some());
        assert!(r.stop(1.0, 1.0 - 1e-9).is_none());
    }
}
