//! Every model: names, ids and parameter groups as COLMAP's; analytic
//! Jacobians against five-point central differences at seeded random parameters
//! near typical values and random points in the field of view; the pixel of
//! `img_from_cam_with_jacobians` identical to `img_from_cam`'s; where the
//! models are undefined; a few pixels computed by pycolmap 4.2.1.

use super::*;
use std::f64::consts::PI;

/// splitmix64: seeded, no dependencies.
struct Rng(u64);

impl Rng {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [lo, hi).
    fn range(&mut self, lo: f64, hi: f64) -> f64 {
        let unit = (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
        lo + (hi - lo) * unit
    }
    /// Uniform in (−h, h).
    fn sym(&mut self, h: f64) -> f64 {
        self.range(-h, h)
    }
}

/// Half-widths of the distortion parameters around 0, typical of real
/// calibrations (higher orders smaller).
fn extra_half_widths(m: AnyModel) -> &'static [f64] {
    match m {
        AnyModel::SimpleRadial => &[0.1],
        AnyModel::Radial => &[0.1, 0.05],
        AnyModel::OpenCv => &[0.1, 0.05, 0.01, 0.01],
        AnyModel::OpenCvFisheye => &[0.05, 0.02, 0.01, 0.005],
        AnyModel::FullOpenCv => &[0.1, 0.05, 0.01, 0.01, 0.02, 0.1, 0.05, 0.02],
        AnyModel::SimpleRadialFisheye => &[0.05],
        AnyModel::RadialFisheye => &[0.05, 0.02],
        AnyModel::ThinPrismFisheye => &[0.05, 0.02, 0.005, 0.005, 0.01, 0.005, 0.005, 0.005],
        AnyModel::RadTanThinPrismFisheye => &[
            0.05, 0.02, 0.01, 0.005, 0.002, 0.001, 0.005, 0.005, 0.005, 0.002, 0.005, 0.002,
        ],
        AnyModel::SimpleDivision | AnyModel::Division => &[0.1],
        _ => &[],
    }
}

/// Parameters near those of a 640×480 camera with f ≈ 500. Case `i`
/// selects FOV's branch: ω² < 10⁻⁴ (its expansion in ω) every third case.
fn sample_params(m: AnyModel, rng: &mut Rng, i: usize) -> Vec<f64> {
    let mut p = vec![0.0; m.num_params()];
    if m == AnyModel::Equirectangular {
        let w = rng.range(600.0, 4000.0).round();
        p[0] = w;
        p[1] = (w / 2.0 * rng.range(0.9, 1.1)).round();
        return p;
    }
    for &k in m.focal_length_idxs() {
        p[k] = rng.range(400.0, 600.0);
    }
    let c = m.principal_point_idxs();
    p[c[0]] = 320.0 + rng.sym(10.0);
    p[c[1]] = 240.0 + rng.sym(10.0);
    let e = m.extra_params_idxs();
    match m {
        AnyModel::Fov => {
            p[e[0]] = if i % 3 == 0 {
                rng.range(0.001, 0.009)
            } else {
                rng.range(0.2, 1.2)
            }
        }
        AnyModel::Eucm => {
            p[e[0]] = rng.range(0.3, 0.8);
            p[e[1]] = rng.range(0.8, 1.2);
        }
        _ => {
            let h = extra_half_widths(m);
            assert_eq!(h.len(), e.len(), "{m}");
            for (&k, &h) in e.iter().zip(h) {
                p[k] = rng.sym(h);
            }
        }
    }
    p
}

/// A point in front of the camera within the model's field of view (wide
/// for the fisheye-like models), at depth 0.5 to 20; near the optical axis
/// (|u/w|, |v/w| < 10⁻³) every fifth case, for the small-angle branches.
/// EQUIRECTANGULAR: any direction away from the seam behind the camera and
/// from the poles.
fn sample_point(m: AnyModel, rng: &mut Rng, i: usize) -> [f64; 3] {
    let depth = rng.range(0.5, 20.0);
    if m == AnyModel::Equirectangular {
        let theta = rng.sym(PI - 0.2);
        let phi = rng.sym(PI / 2.0 - 0.2);
        return [
            depth * phi.cos() * theta.sin(),
            -depth * phi.sin(),
            depth * phi.cos() * theta.cos(),
        ];
    }
    let wide = m.name().contains("FISHEYE") || matches!(m, AnyModel::Fov | AnyModel::Eucm);
    let half = if i % 5 == 4 {
        1e-3
    } else if wide {
        1.0
    } else {
        0.6
    };
    let (a, b) = (rng.sym(half), rng.sym(half));
    [a * depth, b * depth, depth]
}

/// The derivative of `f` at `x` by the five-point central difference
/// (f(x−2h) − 8f(x−h) + 8f(x+h) − f(x+2h))/12h, h = 10⁻⁴·max(|x|, 1): its
/// truncation error is h⁴·|f⁽⁵⁾|/30, its rounding about 1.5·ε·|pixel|/h.
fn central_difference(x: f64, f: impl Fn(f64) -> [f64; 2]) -> [f64; 2] {
    let h = 1e-4 * x.abs().max(1.0);
    let (m2, m1, p1, p2) = (f(x - 2.0 * h), f(x - h), f(x + h), f(x + 2.0 * h));
    [0, 1].map(|r| (m2[r] - 8.0 * m1[r] + 8.0 * p1[r] - p2[r]) / (12.0 * h))
}

/// Tolerance of |analytic − central difference| / (1 + |analytic|). The
/// differences' rounding is below 10⁻⁸ px per unit at these pixels (up to
/// 4000 px) and steps; their truncation smaller still.
const FD_TOL: f64 = 1e-7;

/// Checks one (params, point): returns the worst FD error seen.
fn check_one(m: AnyModel, params: &[f64], p: [f64; 3]) -> f64 {
    let n = m.num_params();
    let xy = m
        .img_from_cam(params, p)
        .unwrap_or_else(|| panic!("{m}: no pixel for {p:?} with {params:?}"));
    let mut d_params = vec![f64::NAN; 2 * n];
    let mut d_point = [f64::NAN; 6];
    let xy_j = m
        .img_from_cam_with_jacobians(params, p, &mut d_params, &mut d_point)
        .unwrap_or_else(|| panic!("{m}: no Jacobian for {p:?} with {params:?}"));
    assert_eq!(
        xy.map(f64::to_bits),
        xy_j.map(f64::to_bits),
        "{m}: img_from_cam {xy:?} but img_from_cam_with_jacobians {xy_j:?}"
    );
    assert!(
        d_params.iter().chain(&d_point).all(|d| d.is_finite()),
        "{m}: Jacobians not all written or not finite: {d_params:?} {d_point:?}"
    );
    let mut worst = 0.0f64;
    let mut compare = |what: String, analytic: [f64; 2], fd: [f64; 2]| {
        for r in 0..2 {
            let err = (analytic[r] - fd[r]).abs() / (1.0 + analytic[r].abs());
            assert!(
                err <= FD_TOL,
                "{m}: ∂{}/∂{what} analytic {} but central difference {} (rel. error {err:.2e}) at {p:?} with {params:?}",
                ["x", "y"][r],
                analytic[r],
                fd[r]
            );
            worst = worst.max(err);
        }
    };
    for j in 0..n {
        let fd = central_difference(params[j], |x| {
            let mut q = params.to_vec();
            q[j] = x;
            m.img_from_cam(&q, p).unwrap()
        });
        compare(
            m.param_names()[j].to_string(),
            [d_params[j], d_params[n + j]],
            fd,
        );
    }
    for i in 0..3 {
        let fd = central_difference(p[i], |x| {
            let mut q = p;
            q[i] = x;
            m.img_from_cam(params, q).unwrap()
        });
        compare(
            ["u", "v", "w"][i].to_string(),
            [d_point[i], d_point[3 + i]],
            fd,
        );
    }
    worst
}

#[test]
fn jacobians_match_central_differences_for_every_model() {
    for (k, m) in AnyModel::ALL.into_iter().enumerate() {
        let mut rng = Rng(0x5EED_0000 + k as u64);
        let mut worst = 0.0f64;
        let mut fov_branches = [0usize; 3];
        for i in 0..300 {
            let params = sample_params(m, &mut rng, i);
            let p = sample_point(m, &mut rng, i);
            if m == AnyModel::Fov {
                // Stay clear of COLMAP's switch between branches, where the
                // expansions meet the exact factor only approximately.
                let r2 = (p[0] * p[0] + p[1] * p[1]) / (p[2] * p[2]);
                if (r2 / 1e-4 - 1.0).abs() < 0.2 {
                    continue;
                }
                let o2 = params[4] * params[4];
                fov_branches[if o2 < 1e-4 {
                    0
                } else if r2 < 1e-4 {
                    1
                } else {
                    2
                }] += 1;
            }
            worst = worst.max(check_one(m, &params, p));
        }
        if m == AnyModel::Fov {
            assert!(
                fov_branches.iter().all(|&c| c >= 20),
                "FOV branches {fov_branches:?}"
            );
        }
        eprintln!(
            "{:28} worst |analytic − FD|/(1 + |analytic|) = {worst:.1e}",
            m.name()
        );
    }
}

/// The fisheye Jacobian's series (used where r² < 10⁻⁴) agrees with the
/// exact expression where both are accurate, and meets it at the switch:
/// its terms are too small for the finite differences above to see.
#[test]
fn fisheye_series_meets_the_exact_slope() {
    let exact = |r: f64| (1.0 / (1.0 + r * r) - r.atan() / r) / (r * r);
    for r in [3e-3, 5e-3, 8e-3, 9.999e-3] {
        let series = atan_ratio_slope(r * r, r.atan() / r);
        // The exact form's cancellation costs about ε/r² ≤ 3·10⁻¹¹.
        assert!(
            (series - exact(r)).abs() < 1e-9,
            "r = {r}: {series} vs {}",
            exact(r)
        );
    }
    let below = atan_ratio_slope(1e-4 * (1.0 - 1e-12), 0.0);
    let above = atan_ratio_slope(1e-4, 0.01f64.atan() / 0.01);
    assert!((below - above).abs() < 1e-10, "{below} vs {above}");
}

#[test]
fn names_ids_and_parameter_groups_are_colmaps() {
    for (id, m) in AnyModel::ALL.into_iter().enumerate() {
        assert_eq!(m.id(), id as i32);
        assert_eq!(AnyModel::from_id(id as i32), Some(m));
        assert_eq!(AnyModel::from_name(m.name()).unwrap(), m);
        assert_eq!(m.name().parse::<AnyModel>().unwrap(), m);
        assert_eq!(m.to_string(), m.name());
        assert_eq!(m.param_names().len(), m.num_params(), "{m}");
        // COLMAP's groups: focal lengths, principal point, extra (or the
        // metadata), in this order, covering every parameter once.
        let order: Vec<usize> = [
            m.focal_length_idxs(),
            m.principal_point_idxs(),
            m.extra_params_idxs(),
            m.metadata_params_idxs(),
        ]
        .concat();
        assert_eq!(order, (0..m.num_params()).collect::<Vec<_>>(), "{m}");
    }
    assert_eq!(AnyModel::from_id(-1), None);
    assert_eq!(AnyModel::from_id(18), None);
    let err = AnyModel::from_name("simple_pinhole").unwrap_err();
    assert!(err.to_string().contains("\"simple_pinhole\""), "{err}");
    assert!(err.to_string().contains("SIMPLE_PINHOLE, PINHOLE"), "{err}");
    // Spot checks against pycolmap 4.2.1's params_info and groups.
    assert_eq!(
        RadTanThinPrismFisheye::PARAM_NAMES,
        [
            "fx", "fy", "cx", "cy", "k0", "k1", "k2", "k3", "k4", "k5", "p0", "p1", "s0", "s1",
            "s2", "s3"
        ]
    );
    assert_eq!(ThinPrismFisheye::PARAM_NAMES[10..], ["sx1", "sy1"]);
    assert_eq!(FullOpenCv::PARAM_NAMES[4..8], ["k1", "k2", "p1", "p2"]);
    assert_eq!(SimpleRadialFisheye::MODEL_ID, 8);
    assert_eq!(SimpleDivision::FOCAL_LENGTH_IDXS, [0]);
    assert_eq!(Eucm::EXTRA_PARAMS_IDXS, [4, 5]);
    assert_eq!(Equirectangular::METADATA_PARAMS_IDXS, [0, 1]);
    assert!(Equirectangular::FOCAL_LENGTH_IDXS.is_empty());
}

#[test]
fn undefined_where_colmap_is() {
    let mut rng = Rng(7);
    for (k, m) in AnyModel::ALL.into_iter().enumerate() {
        let params = sample_params(m, &mut rng, k + 1);
        let behind = [
            [0.1, 0.2, -1.0],
            [0.1, 0.2, 0.0],
            [0.0, 0.0, 0.0],
            [0.1, 0.2, 1e-17],
        ];
        for p in behind {
            let got = m.img_from_cam(&params, p);
            match m {
                AnyModel::Equirectangular => {
                    assert_eq!(got.is_none(), p == [0.0; 3], "{m} {p:?}: {got:?}")
                }
                // COLMAP has no depth test here: see division.rs.
                AnyModel::SimpleDivision | AnyModel::Division => {}
                _ => assert_eq!(got, None, "{m} {p:?}"),
            }
        }
    }
    // Division: with k ≥ 0 a point behind the camera is on the ray opposite
    // to the one imaged (COLMAP: the antipode's pixel, or ∞ when k = 0).
    for k in [0.0, 0.05] {
        let params = [500.0, 320.0, 240.0, k];
        assert_eq!(
            SimpleDivision::img_from_cam(&params, [0.1, 0.2, -1.0]),
            None
        );
        assert!(SimpleDivision::img_from_cam(&params, [0.1, 0.2, 1.0]).is_some());
    }
    // With k < 0 it images past 90°: w < 0 can have a pixel, as in COLMAP.
    let params = [500.0, 320.0, 240.0, -0.5];
    let xy = SimpleDivision::img_from_cam(&params, [1.0, 1.0, -0.1]).unwrap();
    let s = 2.0 / (-0.1 + (0.01f64 + 4.0 * 2.0 * 0.5).sqrt());
    assert!((xy[0] - (500.0 * s + 320.0)).abs() < 1e-9, "{xy:?}");
    // Negative discriminant.
    assert_eq!(
        SimpleDivision::img_from_cam(&[500.0, 320.0, 240.0, 1.0], [1.0, 0.0, 1.0]),
        None
    );
    // EQUIRECTANGULAR at a pole: COLMAP's pixel, but no Jacobian.
    let params = [640.0, 320.0];
    assert_eq!(
        Equirectangular::img_from_cam(&params, [0.0, -2.0, 0.0]),
        Some([320.0, 0.0])
    );
    let (mut dp, mut dx) = ([0.0; 4], [0.0; 6]);
    assert_eq!(
        Equirectangular::img_from_cam_with_jacobians(&params, [0.0, -2.0, 0.0], &mut dp, &mut dx),
        None
    );
    // A pixel that would not be finite (FULL_OPENCV's denominator zero).
    let mut params = [
        500.0, 500.0, 320.0, 240.0, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0,
    ];
    assert_eq!(FullOpenCv::img_from_cam(&params, [1.0, 0.0, 1.0]), None);
    params[9] = 0.0;
    assert!(FullOpenCv::img_from_cam(&params, [1.0, 0.0, 1.0]).is_some());
}

/// Pixels printed by pycolmap 4.2.1's `Camera.img_from_cam` for
/// `Camera.create_from_model_name(1, name, 500.0, 640, 480)` (its default
/// parameters) and the point (0.1, 0.2, 1).
#[test]
fn pixels_of_pycolmap() {
    let p = [0.1, 0.2, 1.0];
    let cases: [(&str, &[f64], [f64; 2]); 3] = [
        ("SIMPLE_PINHOLE", &[500.0, 320.0, 240.0], [370.0, 340.0]),
        (
            "FOV",
            &[500.0, 500.0, 320.0, 240.0, 0.01],
            [370.0003333356667, 340.0006666713334],
        ),
        (
            "EQUIRECTANGULAR",
            &[640.0, 480.0],
            [330.1521655777771, 270.01397262043224],
        ),
    ];
    for (name, params, want) in cases {
        let got = AnyModel::from_name(name)
            .unwrap()
            .img_from_cam(params, p)
            .unwrap();
        for r in 0..2 {
            assert!(
                (got[r] - want[r]).abs() < 1e-9,
                "{name}: {got:?}, pycolmap {want:?}"
            );
        }
    }
}

#[test]
fn visit_reaches_the_static_type() {
    struct Name;
    impl ModelVisitor for Name {
        type Output = (&'static str, usize);
        fn visit<M: Intrinsics>(self) -> Self::Output {
            (M::NAME, M::NUM_PARAMS)
        }
    }
    for m in AnyModel::ALL {
        assert_eq!(m.visit(Name), (m.name(), m.num_params()));
    }
}

/// Every supported camera's block size has kernels of its own
/// (camera::BLOCK_SIZES): none runs the block kernels' fallback, which
/// reads the size at run time.
#[test]
fn every_camera_block_size_has_its_kernels() {
    use crate::camera::{
        BalCamera, CameraModel, ColmapCamera, KanataniCamera, RigCamera, BLOCK_SIZES,
    };
    struct Dims;
    impl ModelVisitor for Dims {
        type Output = [usize; 2];
        fn visit<M: Intrinsics>(self) -> Self::Output {
            [ColmapCamera::<M>::DIM, RigCamera::<M>::DIM]
        }
    }
    let mut dims = vec![BalCamera::DIM, KanataniCamera::DIM];
    for m in AnyModel::ALL {
        dims.extend(m.visit(Dims));
    }
    for d in &dims {
        assert!(
            BLOCK_SIZES.contains(d),
            "block size {d} has no kernels of its own"
        );
    }
    for s in BLOCK_SIZES {
        assert!(dims.contains(&s), "block size {s} is no camera's");
    }
}
