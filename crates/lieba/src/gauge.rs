//! The gauge (method.md §5, Eqs. 26–27).
//!
//! Scale and the world frame are unobservable. The problem is normalised so
//! that camera 1 sits at the origin with R₁ = I and camera 2 has j·t₂ = 1,
//!
//! ```text
//!     X′ = R₁ᵀ (X − t₁)/s,   R′κ = R₁ᵀ Rκ,   t′κ = R₁ᵀ (tκ − t₁)/s,
//!     s  = j · R₁ᵀ (t₂ − t₁)                                   (Eq. 27)
//! ```
//!
//! and those 7 unknowns (t₁, ω₁, j·t₂) are held constant. lieba divides by
//! |s| rather than s: dividing by a negative s would also reflect the scene
//! through the origin and put every point behind the cameras, so when
//! camera 2 lies on the negative side of the axis its component is fixed to
//! −1 instead of 1 (the same gauge, the other orientation). j is the axis
//! along which camera 2 is displaced most in camera 1's frame (so s is as
//! far from 0 as it can be), unless the caller names it. After solving, the
//! inverse map X = s R₁ X′ + t₁ (and likewise for the cameras) returns the
//! result to the caller's frame.
//!
//! The component held is one of the camera's `CENTRE` parameters: the
//! optical centre for the paper's camera (then it is ±1 along j), the
//! translation of P = RX + t for BAL cameras (then the largest component of
//! camera 2's normalised translation, held at its value, since a component
//! near 0 would not fix the scale).
//!
//! `GaugeAxis::None` applies no gauge: nothing is normalised or held, and
//! the damping keeps the steps finite (as Ceres does). `Auto` becomes
//! `None` when the caller holds points or pose parameters constant: those
//! already fix the frame, and the gauge's constants would over-constrain
//! it.
//!
//! `Auto` is the paper's gauge for the paper's camera and no gauge for the
//! BAL camera (`GaugeParams::AUTO_GAUGE`). Holding camera 1 does not move
//! the minimum, but it changes the path LM takes: the damping λ·diag(H)
//! then acts on coordinates anchored at camera 1, in which a gentle bend of
//! a long chain or ring of cameras is a large motion of the far cameras,
//! so the soft modes are damped hard and LM creeps. Left free, the damped
//! step takes the smallest representative of each motion. Measured with 2
//! threads (`lieba solve FILE --gauge-axis auto|none`, the paper's gauge
//! against none): a synthetic ring of 1000 cameras reaches Ceres
//! SPARSE_SCHUR's final cost in 3 iterations instead of more than 25;
//! problem-16-22106 reaches Ceres' cost in 5 iterations instead of 7,
//! problem-49-7776 in 26 instead of 27. On the dinosaur the paper's gauge
//! is the method (and 127 against 133 iterations), so it stays there.
//!
//! Without a gauge the 7 unobservable freedoms still are no unknowns of the
//! statistic: dof of Eq. 33 counts them out (`free_freedoms`), so e does
//! not depend on the choice.

use crate::camera::{BalCamera, CameraModel, ColmapCamera, KanataniCamera, RigCamera};
use crate::error::{Error, GaugeFailure, Result};
use crate::intrinsics::Intrinsics;
use crate::options::GaugeAxis;
use crate::problem::Problem;
use crate::so3::{self, Mat3};

/// What the gauge needs to know of a camera model: which tangent parameters
/// it holds, and what `GaugeAxis::Auto` means for the model. Gauge policy,
/// kept here with the gauge rather than in the camera trait.
pub trait GaugeParams: CameraModel {
    /// Index in the tangent vector of the three "centre" parameters and of
    /// the three rotation parameters (the gauge holds camera 1's, and one
    /// centre component of camera 2).
    const CENTRE: usize;
    const ROTATION: usize;
    /// Whether the `CENTRE` parameters are the optical centre itself (then
    /// the component held is ±1 along the gauge axis).
    const CENTRE_IS_OPTICAL_CENTRE: bool;
    /// Whether `GaugeAxis::Auto` applies the paper's gauge to this model,
    /// or leaves the frame free for the damping, as Ceres and COLMAP do (see
    /// the module documentation for why).
    const AUTO_GAUGE: bool;
    /// The current values of the three `CENTRE` parameters.
    fn gauge_translation(&self) -> [f64; 3];
}

/// The paper's camera: t is the optical centre, and `auto` is the paper's
/// gauge.
impl GaugeParams for KanataniCamera {
    const CENTRE: usize = crate::camera::kanatani::T;
    const ROTATION: usize = crate::camera::kanatani::OMEGA;
    const CENTRE_IS_OPTICAL_CENTRE: bool = true;
    const AUTO_GAUGE: bool = true;
    fn gauge_translation(&self) -> [f64; 3] {
        self.t
    }
}

/// BAL's camera: t of P = RX + t; `auto` leaves the frame free.
impl GaugeParams for BalCamera {
    const CENTRE: usize = crate::camera::bal::T;
    const ROTATION: usize = crate::camera::bal::OMEGA;
    const CENTRE_IS_OPTICAL_CENTRE: bool = false;
    const AUTO_GAUGE: bool = false;
    fn gauge_translation(&self) -> [f64; 3] {
        self.t
    }
}

/// A COLMAP image: t of x_cam = RX + t; `auto` leaves the frame free.
impl<M: Intrinsics> GaugeParams for ColmapCamera<M> {
    const CENTRE: usize = crate::camera::colmap::T;
    const ROTATION: usize = crate::camera::colmap::OMEGA;
    const CENTRE_IS_OPTICAL_CENTRE: bool = false;
    const AUTO_GAUGE: bool = false;
    fn gauge_translation(&self) -> [f64; 3] {
        self.t
    }
}

/// A rig's image: the frame's rig_from_world (the gauge acts on frames, as
/// COLMAP's does); `auto` leaves the frame free.
impl<M: Intrinsics> GaugeParams for RigCamera<M> {
    const CENTRE: usize = crate::camera::rig::T_F;
    const ROTATION: usize = crate::camera::rig::OMEGA_F;
    const CENTRE_IS_OPTICAL_CENTRE: bool = false;
    const AUTO_GAUGE: bool = false;
    fn gauge_translation(&self) -> [f64; 3] {
        self.t_f
    }
}

/// The similarity of Eq. 27 and the constant parameters it implies.
#[derive(Clone, Debug)]
pub(crate) struct Gauge {
    r1: Mat3,
    t1: [f64; 3],
    /// |s| of Eq. 27.
    pub scale: f64,
    /// The value camera 2's component is held at (±1 for the paper's camera).
    pub fixed_value: f64,
    /// The camera-2 component held (0, 1, 2 of the `CENTRE` parameters).
    pub component: usize,
    /// False for `GaugeAxis::None`: the identity, nothing held.
    pub active: bool,
    /// Per camera, the bits of the tangent parameters the gauge holds.
    pub fixed: Vec<u32>,
    /// The unobservable freedoms (7) left among the unknowns when no gauge
    /// is applied and no constant fixes the frame; 0 otherwise.
    pub free_freedoms: usize,
}

impl Gauge {
    /// Chooses the gauge for `problem` (needs at least 2 cameras whose
    /// centres differ).
    pub fn choose<C: GaugeParams>(problem: &Problem<C>, axis: GaugeAxis) -> Result<Self> {
        // Cameras no observation sees take no part (they are held whole).
        let mut seen = vec![false; problem.num_cameras()];
        for o in &problem.observations {
            seen[o.camera as usize] = true;
        }
        let any_fixed_point = problem.fixed_points.iter().any(|&f| f);
        Self::choose_from(
            &problem.cameras,
            &problem.fixed,
            &seen,
            any_fixed_point,
            axis,
        )
    }

    /// As [`Gauge::choose`], from the parts it depends on: the cameras, the
    /// caller's constant parameters, which cameras some observation sees
    /// and whether some point is constant (a distributed solve knows these
    /// without the observations).
    pub fn choose_from<C: GaugeParams>(
        cameras: &[C],
        caller_fixed: &[u32],
        seen: &[bool],
        any_fixed_point: bool,
        axis: GaugeAxis,
    ) -> Result<Self> {
        let pose_bits = (0b111u32 << C::CENTRE) | (0b111 << C::ROTATION);
        let num_cameras = cameras.len();
        let user_fixes_frame = any_fixed_point
            || (0..num_cameras).any(|k| seen[k] && caller_fixed[k] & pose_bits != 0);
        let free = axis == GaugeAxis::None || (axis == GaugeAxis::Auto && !C::AUTO_GAUGE);
        if free || (axis == GaugeAxis::Auto && user_fixes_frame) {
            return Ok(Gauge {
                free_freedoms: if user_fixes_frame { 0 } else { 7 },
                r1: so3::IDENTITY,
                t1: [0.0; 3],
                scale: 1.0,
                fixed_value: 0.0,
                component: 0,
                active: false,
                fixed: vec![0; num_cameras],
            });
        }
        if user_fixes_frame {
            return Err(Error::Gauge(GaugeFailure::FrameFixedByConstants {
                axis: axis.word(),
            }));
        }
        if num_cameras < 2 {
            return Err(Error::Gauge(GaugeFailure::TooFewCameras));
        }
        let (c1, c2) = (&cameras[0], &cameras[1]);
        let (r1, t1) = (c1.rotation(), c1.centre());
        let t2 = c2.centre();
        let d = so3::mul_t_vec(&r1, &[t2[0] - t1[0], t2[1] - t1[1], t2[2] - t1[2]]);
        let largest = |v: &[f64; 3]| {
            (0..3)
                .max_by(|&a, &b| v[a].abs().total_cmp(&v[b].abs()))
                .unwrap_or(0)
        };
        let axis = match axis {
            GaugeAxis::X => 0,
            GaugeAxis::Y => 1,
            GaugeAxis::Z => 2,
            _ => largest(&d),
        };
        let baseline = so3::dot(&d, &d).sqrt();
        if !(baseline > 0.0) || !baseline.is_finite() {
            return Err(Error::Gauge(GaugeFailure::SameCentre));
        }
        let scale = d[axis].abs();
        // |s| must be a usable fraction of the baseline, or the normalised
        // problem is scaled by a near-zero number.
        if !(scale > 1e-6 * baseline) {
            return Err(Error::Gauge(GaugeFailure::NotDisplaced {
                axis,
                displacement: d,
            }));
        }
        // The component of camera 2 to hold, in the normalised frame.
        let v = c2.in_frame(&r1, &t1, scale).gauge_translation();
        let component = if C::CENTRE_IS_OPTICAL_CENTRE {
            axis // the centre itself: ±1 along j
        } else {
            largest(&v)
        };
        let norm = so3::dot(&v, &v).sqrt();
        if !(v[component].abs() > 1e-6 * norm) {
            return Err(Error::Gauge(GaugeFailure::NoComponent { values: v }));
        }
        let mut fixed = vec![0u32; num_cameras];
        fixed[0] = pose_bits;
        fixed[1] = 1 << (C::CENTRE + component);
        Ok(Gauge {
            r1,
            t1,
            scale,
            fixed_value: v[component],
            component,
            active: true,
            fixed,
            free_freedoms: 0,
        })
    }

    /// The axis whose component of camera 2 is held, or `None` when no
    /// gauge is applied.
    pub fn axis(&self) -> GaugeAxis {
        match (self.active, self.component) {
            (false, _) => GaugeAxis::None,
            (true, 0) => GaugeAxis::X,
            (true, 1) => GaugeAxis::Y,
            _ => GaugeAxis::Z,
        }
    }

    /// Moves the problem into the normalised frame.
    pub fn normalise<C: CameraModel>(&self, problem: &mut Problem<C>) {
        self.normalise_cameras(&mut problem.cameras);
        self.normalise_points(&mut problem.points);
    }

    /// Moves cameras into the normalised frame.
    pub fn normalise_cameras<C: CameraModel>(&self, cameras: &mut [C]) {
        if !self.active {
            return;
        }
        for c in cameras {
            *c = c.in_frame(&self.r1, &self.t1, self.scale);
        }
    }

    /// Moves points into the normalised frame.
    pub fn normalise_points(&self, points: &mut [[f64; 3]]) {
        if !self.active {
            return;
        }
        for x in points {
            let d = [x[0] - self.t1[0], x[1] - self.t1[1], x[2] - self.t1[2]];
            let p = so3::mul_t_vec(&self.r1, &d);
            *x = [p[0] / self.scale, p[1] / self.scale, p[2] / self.scale];
        }
    }

    /// Moves the problem back to the frame it was given in.
    pub fn restore<C: CameraModel>(&self, problem: &mut Problem<C>) {
        self.restore_cameras(&mut problem.cameras);
        self.restore_points(&mut problem.points);
    }

    /// Moves cameras back to the frame they were given in.
    pub fn restore_cameras<C: CameraModel>(&self, cameras: &mut [C]) {
        if !self.active {
            return;
        }
        // The inverse of X′ = R₁ᵀ(X − t₁)/s is the same kind of map with
        // R = R₁ᵀ, t = −R₁ᵀ t₁ / s, scale 1/s.
        let rinv = so3::transpose(&self.r1);
        let tt = so3::mul_t_vec(&self.r1, &self.t1);
        let tinv = [
            -tt[0] / self.scale,
            -tt[1] / self.scale,
            -tt[2] / self.scale,
        ];
        let sinv = 1.0 / self.scale;
        for c in cameras {
            *c = c.in_frame(&rinv, &tinv, sinv);
        }
    }

    /// Moves points back to the frame they were given in.
    pub fn restore_points(&self, points: &mut [[f64; 3]]) {
        if !self.active {
            return;
        }
        for x in points {
            let p = so3::mul_vec(&self.r1, x);
            *x = [
                p[0] * self.scale + self.t1[0],
                p[1] * self.scale + self.t1[1],
                p[2] * self.scale + self.t1[2],
            ];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::paper::synthetic::{synthetic_bal, SyntheticOptions};
    use crate::schur::schur_equals_dense::problem;

    fn wire<C: CameraModel>(c: &C) -> Vec<f64> {
        let mut out = Vec::new();
        c.to_wire(&mut out);
        out
    }

    /// Every number of `got` within 1e-12 of `expected`'s (relative to its
    /// size, at least 1).
    fn assert_near(what: &str, got: &[f64], expected: &[f64]) {
        for (i, (a, b)) in got.iter().zip(expected).enumerate() {
            assert!(
                (a - b).abs() <= 1e-12 * b.abs().max(1.0),
                "{what}[{i}]: {a} vs {b}"
            );
        }
    }

    fn bal_problem() -> Problem<BalCamera> {
        let o = SyntheticOptions {
            cameras: 5,
            points: 40,
            views: 3,
            noise_px: 0.5,
            seed: 11,
        };
        synthetic_bal(&o).expect("a synthetic problem").0
    }

    /// Normalising then restoring gives back every camera and point (to
    /// rounding), for the paper's camera and BAL's, in each gauge that
    /// applies; the normalised frame is the one Eq. 27 says: camera 1 at
    /// the origin with R₁ = I, camera 2's held component at its value (±1
    /// along the axis for the paper's camera); and no predicted pixel
    /// moves.
    #[test]
    fn normalise_then_restore_is_the_identity() {
        fn check<C: GaugeParams>(p: &Problem<C>, axis: GaugeAxis) {
            let gauge = Gauge::choose(p, axis).expect("a usable gauge");
            assert!(gauge.active);
            let mut q = p.clone();
            gauge.normalise(&mut q);
            let c1 = &q.cameras[0];
            assert_near("camera 1's centre", &c1.centre(), &[0.0; 3]);
            let r1: Vec<f64> = c1.rotation().iter().flatten().copied().collect();
            let identity: Vec<f64> = so3::IDENTITY.iter().flatten().copied().collect();
            assert_near("camera 1's rotation", &r1, &identity);
            let held = q.cameras[1].gauge_translation()[gauge.component];
            assert_near("camera 2's held component", &[held], &[gauge.fixed_value]);
            if C::CENTRE_IS_OPTICAL_CENTRE {
                assert_eq!(gauge.fixed_value.abs(), 1.0);
            }
            for o in p.observations() {
                let (c, a) = (o.camera as usize, o.point as usize);
                let before = p.cameras[c].project(&p.points[a]).expect("in front");
                let after = q.cameras[c].project(&q.points[a]).expect("in front");
                for k in 0..2 {
                    assert!((before[k] - after[k]).abs() < 1e-9, "{axis:?}: pixel moved");
                }
            }
            gauge.restore(&mut q);
            for (a, b) in q.cameras.iter().zip(&p.cameras) {
                assert_near("camera", &wire(a), &wire(b));
            }
            for (a, b) in q.points.iter().zip(&p.points) {
                assert_near("point", a, b);
            }
        }
        let p = problem();
        for axis in [GaugeAxis::Auto, GaugeAxis::X, GaugeAxis::Y] {
            check(&p, axis);
        }
        let bal = bal_problem();
        for axis in [GaugeAxis::X, GaugeAxis::Y, GaugeAxis::Z] {
            check(&bal, axis);
        }
    }

    /// The gauge holds exactly 7 freedoms: camera 1's 3 centre and 3
    /// rotation parameters and one centre component of camera 2. With no
    /// gauge nothing is held, nothing moves, and the 7 freedoms are left
    /// among the unknowns; constants that fix the frame leave none.
    #[test]
    fn the_gauge_holds_exactly_seven_freedoms() {
        type K = KanataniCamera;
        let p = problem();
        let gauge = Gauge::choose(&p, GaugeAxis::Auto).expect("a usable gauge");
        let total: u32 = gauge.fixed.iter().map(|f| f.count_ones()).sum();
        assert_eq!(total, 7);
        assert_eq!(
            gauge.fixed[0],
            (0b111 << K::CENTRE) | (0b111 << K::ROTATION)
        );
        assert_eq!(gauge.fixed[1], 1 << (K::CENTRE + gauge.component));
        assert!(gauge.fixed[2..].iter().all(|&f| f == 0));
        assert_eq!(gauge.free_freedoms, 0);
        // Camera 2 is displaced most along x in camera 1's frame.
        assert_eq!(gauge.axis(), GaugeAxis::X);

        let none = Gauge::choose(&p, GaugeAxis::None).expect("no gauge");
        assert!(!none.active);
        assert_eq!(none.axis(), GaugeAxis::None);
        assert!(none.fixed.iter().all(|&f| f == 0));
        assert_eq!(none.free_freedoms, 7);
        let mut q = p.clone();
        none.normalise(&mut q);
        assert_eq!(q.points, p.points);
        assert_eq!(q.cameras, p.cameras);

        // BAL's `auto` leaves the frame free.
        let bal = Gauge::choose(&bal_problem(), GaugeAxis::Auto).expect("no gauge");
        assert!(!bal.active);
        assert_eq!(bal.free_freedoms, 7);

        // A constant point fixes the frame: `auto` adds nothing, and the
        // freedoms are no longer free; a named axis is refused.
        let mut fixed_point = p.clone();
        fixed_point.fixed_points[0] = true;
        let auto = Gauge::choose(&fixed_point, GaugeAxis::Auto).expect("no gauge");
        assert!(!auto.active);
        assert_eq!(auto.free_freedoms, 0);
        assert!(matches!(
            Gauge::choose(&fixed_point, GaugeAxis::X),
            Err(Error::Gauge(GaugeFailure::FrameFixedByConstants {
                axis: "x"
            }))
        ));
    }

    /// Degenerate configurations are errors naming why, not panics: one
    /// camera; cameras 1 and 2 (or all cameras) at one centre; a centre
    /// that is not finite; camera 2 not displaced along the named axis.
    #[test]
    fn degenerate_configurations_are_errors() {
        let p = problem();
        let gauge_error =
            |q: &Problem<KanataniCamera>, axis: GaugeAxis| match Gauge::choose(q, axis) {
                Err(Error::Gauge(f)) => f,
                Err(e) => panic!("expected a gauge failure, got {e}"),
                Ok(g) => panic!("expected a gauge failure, got the gauge {g:?}"),
            };
        let one = Gauge::choose_from(&p.cameras[..1], &[0], &[true], false, GaugeAxis::Auto);
        assert!(matches!(
            one,
            Err(Error::Gauge(GaugeFailure::TooFewCameras))
        ));

        let mut same = p.clone();
        let centre = same.cameras[0].t;
        for c in &mut same.cameras {
            c.t = centre;
        }
        assert_eq!(
            gauge_error(&same, GaugeAxis::Auto),
            GaugeFailure::SameCentre
        );
        assert_eq!(gauge_error(&same, GaugeAxis::Y), GaugeFailure::SameCentre);

        let mut nan = p.clone();
        nan.cameras[1].t[0] = f64::NAN;
        assert_eq!(gauge_error(&nan, GaugeAxis::Auto), GaugeFailure::SameCentre);

        // Cameras 1 and 2 are at the same height and camera 1 turns about
        // z only: no displacement along z in its frame.
        assert!(matches!(
            gauge_error(&p, GaugeAxis::Z),
            GaugeFailure::NotDisplaced { axis: 2, .. }
        ));
    }
}
