//! Round trips of the writers: for each format, reading what was written
//! gives back what was read, field by field — over the repository's data/
//! files and over small seeded random scenes.
//!
//! * COLMAP text and binary carry everything a [`Scene`] has, so a scene
//!   read back equals the one written, every f64 bit for bit (the text
//!   writer prints shortest round-trip numbers).
//! * A bundle file and a BAL file are compared as what they hold: ids,
//!   keys, colours, f, k1, k2, t and points bit for bit, and BAL's
//!   observations too; the rotation to a few ulps (it passes through a
//!   quaternion in the scene, and BAL's through an angle-axis vector,
//!   whose precision falls as 1/sin θ) and Bundler's x, y to a few ulps of
//!   the pixel coordinate (the scene holds x + c, written back as
//!   (x + c) − c).
//! * PLY (write only) parses back as PLY with the same vertices.
//! * Projection matrices written as a directory of `*.P` files, and the
//!   `projections.txt` of `write_reconstruction`, read back bit for bit.

#[path = "common/scratch.rs"]
mod scratch;
use lieba::io::{
    self, ColmapModel, Format, Keypoint, Scene, SceneCamera, SceneImage, ScenePoint, TrackElement,
};
use scratch::{scratch_dir, Scratch};
use std::collections::HashSet;
use std::path::{Path, PathBuf};

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../data")
        .join(name)
}

fn scratch(name: &str) -> Scratch {
    scratch_dir("lieba-round-trip", name)
}

// ------------------------------------------------------------ generator

/// splitmix64: a few lines, reproducible from the seed.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E3779B97F4A7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58476D1CE4E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D049BB133111EB);
        z ^ (z >> 31)
    }
    fn below(&mut self, n: u64) -> u64 {
        self.next() % n.max(1)
    }
    fn chance(&mut self, p: f64) -> bool {
        self.uniform() < p
    }
    fn uniform(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }
    fn range(&mut self, a: f64, b: f64) -> f64 {
        a + (b - a) * self.uniform()
    }
    /// Any finite f64 a file may hold: ordinary, tiny, huge, subnormal,
    /// signed zeros, integers, and arbitrary bit patterns.
    fn any_f64(&mut self) -> f64 {
        match self.below(9) {
            0 => 0.0,
            1 => -0.0,
            2 => f64::from_bits(self.below(1 << 20)) * if self.chance(0.5) { 1.0 } else { -1.0 },
            3 => self.range(-1e-300, 1e-300),
            4 => self.range(-1e300, 1e300),
            5 => self.below(2000) as f64 - 1000.0,
            6 => loop {
                let v = f64::from_bits(self.next());
                if v.is_finite() {
                    break v;
                }
            },
            _ => self.range(-1e4, 1e4),
        }
    }
    fn pick<T: Copy>(&mut self, items: &[T]) -> T {
        items[self.below(items.len() as u64) as usize]
    }
}

/// `n` distinct ids below `limit`.
fn ids(rng: &mut Rng, n: usize, limit: u64) -> Vec<u64> {
    let mut seen = HashSet::new();
    let mut out = Vec::with_capacity(n);
    while out.len() < n {
        let id = rng.below(limit);
        if seen.insert(id) {
            out.push(id);
        }
    }
    out
}

fn name(rng: &mut Rng) -> String {
    const CHARS: [&str; 12] = ["a", "Z", "0", "_", "-", ".", "/", " ", "é", "漢", "#", "9"];
    loop {
        let n = 1 + rng.below(12) as usize;
        let s: String = (0..n).map(|_| rng.pick(&CHARS)).collect();
        // COLMAP's text files trim the name: no white space at its ends.
        if s.trim() == s {
            return s;
        }
    }
}

/// What a random scene is for.
#[derive(Clone, Copy, PartialEq)]
enum Kind {
    /// Any camera model and any finite number: COLMAP holds them all.
    Colmap,
    /// Cameras a BAL camera can stand for, image ids from 1 (Bundler
    /// numbers cameras by them), points in front of every camera and
    /// keypoints near the image, so that the scene is a BAL problem.
    Bal,
}

/// A random scene with consistent references: each keypoint on a 3-D
/// point is in that point's track once, and nothing else is.
fn random_scene(seed: u64, kind: Kind) -> Scene {
    let mut rng = Rng(seed);
    let mut scene = Scene::default();
    let nc = 1 + rng.below(4) as usize;
    for id in ids(&mut rng, nc, 1 << 32) {
        let model = match kind {
            Kind::Colmap => rng.pick(&ColmapModel::ALL),
            Kind::Bal => rng.pick(&[
                ColmapModel::SimplePinhole,
                ColmapModel::Pinhole,
                ColmapModel::SimpleRadial,
                ColmapModel::Radial,
            ]),
        };
        let params = match kind {
            // Any numbers, but a camera's: its focal lengths positive (the
            // readers refuse others).
            Kind::Colmap => (0..model.num_params())
                .map(|k| {
                    let v = rng.any_f64();
                    if !model.focal_length_idxs().contains(&k) {
                        v
                    } else if v == 0.0 {
                        1.0
                    } else {
                        v.abs()
                    }
                })
                .collect(),
            Kind::Bal => {
                let f = rng.range(300.0, 1500.0);
                let c = [rng.range(100.0, 700.0), rng.range(100.0, 500.0)];
                let k = [rng.range(-0.1, 0.1), rng.range(-0.01, 0.01)];
                match model {
                    ColmapModel::SimplePinhole => vec![f, c[0], c[1]],
                    ColmapModel::Pinhole => vec![f, f, c[0], c[1]],
                    ColmapModel::SimpleRadial => vec![f, c[0], c[1], k[0]],
                    _ => vec![f, c[0], c[1], k[0], k[1]],
                }
            }
        };
        scene.cameras.push(SceneCamera {
            id: id as u32,
            model,
            width: if rng.chance(0.2) {
                u64::MAX
            } else {
                1 + rng.below(10_000)
            },
            height: 1 + rng.below(10_000),
            params,
        });
    }
    let ni = 1 + rng.below(5) as usize;
    let image_ids = match kind {
        Kind::Colmap => ids(&mut rng, ni, 1 << 32),
        Kind::Bal => ids(&mut rng, ni, 2 * ni as u64)
            .iter()
            .map(|i| i + 1)
            .collect(),
    };
    for id in image_ids {
        let q = match kind {
            // Any direction, of norm 1 to rounding (the readers refuse a
            // quaternion far from unit norm).
            Kind::Colmap => loop {
                let q = [0; 4].map(|_| rng.any_f64());
                let big = q.iter().fold(0.0f64, |m, v| m.max(v.abs()));
                if big > 0.0 && big.is_finite() {
                    let q = q.map(|v| v / big);
                    let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
                    break q.map(|v| v / n);
                }
            },
            Kind::Bal => {
                let w = [0; 3].map(|_| rng.range(-0.2, 0.2));
                io::matrix_to_quaternion(&lieba::so3::exp(&w))
            }
        };
        let t = match kind {
            Kind::Colmap => [0; 3].map(|_| rng.any_f64()),
            Kind::Bal => [
                rng.range(-0.5, 0.5),
                rng.range(-0.5, 0.5),
                rng.range(0.0, 1.0),
            ],
        };
        let camera_id = scene.cameras[rng.below(nc as u64) as usize].id;
        scene.images.push(SceneImage {
            id: id as u32,
            name: name(&mut rng),
            camera_id,
            q,
            t,
            keypoints: Vec::new(),
        });
    }
    let np = rng.below(8) as usize;
    // Point ids are read back through an i64 (−1: none).
    for id in ids(&mut rng, np, 1 << 62) {
        let xyz = match kind {
            Kind::Colmap => [0; 3].map(|_| rng.any_f64()),
            Kind::Bal => [
                rng.range(-1.0, 1.0),
                rng.range(-1.0, 1.0),
                rng.range(4.0, 8.0),
            ],
        };
        scene.points.push(ScenePoint {
            id,
            xyz,
            rgb: Some([0; 3].map(|_| rng.below(256) as u8)),
            error: if rng.chance(0.3) { -1.0 } else { rng.any_f64() },
            track: Vec::new(),
        });
    }
    for ii in 0..scene.images.len() {
        let nk = rng.below(9) as usize;
        for k in 0..nk {
            let on = (!scene.points.is_empty() && rng.chance(0.7))
                .then(|| rng.below(scene.points.len() as u64) as usize);
            let xy = match kind {
                Kind::Colmap => [rng.any_f64(), rng.any_f64()],
                Kind::Bal => [rng.range(0.0, 800.0), rng.range(0.0, 600.0)],
            };
            scene.images[ii]
                .keypoints
                .push(Keypoint::new(Some(xy), on.map(|pi| scene.points[pi].id)));
            if let Some(pi) = on {
                let image_id = scene.images[ii].id;
                let track = &mut scene.points[pi].track;
                // Track elements in any order.
                let at = rng.below(track.len() as u64 + 1) as usize;
                track.insert(
                    at,
                    TrackElement {
                        image_id,
                        keypoint: k as u32,
                    },
                );
            }
        }
    }
    scene
}

// --------------------------------------------------------------- COLMAP

/// The three parts of a scene (not what its reader invented).
fn parts(s: &Scene) -> (&[SceneCamera], &[SceneImage], &[ScenePoint]) {
    (&s.cameras, &s.images, &s.points)
}

/// The scene as a COLMAP model holds it: keypoints without a position at
/// the writer's (0, 0), colours 0 0 0 where there are none.
fn as_colmap_holds(s: &Scene) -> Scene {
    let mut s = s.clone();
    s.invented = Default::default();
    for im in &mut s.images {
        for kp in &mut im.keypoints {
            kp.set_xy(Some(kp.xy().unwrap_or([0.0, 0.0])));
        }
    }
    for p in &mut s.points {
        p.rgb.get_or_insert([0, 0, 0]);
    }
    s
}

/// Writes the scene as COLMAP text and binary and reads both back: each
/// must equal what was written, bit for bit; returns the text read back.
fn colmap_round_trip(scene: &Scene, name: &str) -> Scene {
    let want = as_colmap_holds(scene);
    let dir = scratch(name);
    let (txt, bin) = (dir.join("txt"), dir.join("bin"));
    io::write_scene(&txt, Format::Colmap, scene).unwrap();
    io::write_scene(&bin, Format::ColmapBin, scene).unwrap();
    let t = io::read_colmap_text(&txt).unwrap();
    let b = io::read_colmap_binary(&bin).unwrap();
    assert_eq!(parts(&t), parts(&want), "{name}: text");
    assert_eq!(parts(&b), parts(&want), "{name}: binary");
    // Equality of f64s lets −0 pass for 0: compare the bits as well.
    let bits = |s: &Scene| {
        let mut v: Vec<u64> = Vec::new();
        for c in &s.cameras {
            v.extend(c.params.iter().map(|p| p.to_bits()));
        }
        for im in &s.images {
            v.extend(im.q.iter().chain(&im.t).map(|p| p.to_bits()));
            for kp in &im.keypoints {
                v.extend(kp.xy().unwrap().iter().map(|p| p.to_bits()));
            }
        }
        for p in &s.points {
            v.extend(p.xyz.iter().chain([&p.error]).map(|p| p.to_bits()));
        }
        v
    };
    assert_eq!(bits(&t), bits(&want), "{name}: text bits");
    assert_eq!(bits(&b), bits(&want), "{name}: binary bits");
    assert!(t.invented.is_empty() && b.invented.is_empty());
    t
}

#[test]
fn colmap_random_scenes_read_back_bit_for_bit() {
    for seed in 0..300 {
        colmap_round_trip(&random_scene(seed, Kind::Colmap), &format!("colmap-{seed}"));
    }
}

#[test]
fn colmap_data_files_read_back_bit_for_bit() {
    let maupertuis = io::read_colmap_text(&data("colmap-maupertuis")).unwrap();
    let back = colmap_round_trip(&maupertuis, "maupertuis");
    assert_eq!(back, maupertuis);
    // The formats' other data as COLMAP models: what their readers made.
    let (bal, _) = io::read_scene(&data("bal/dubrovnik-3-7-pre.txt"), Format::Bal).unwrap();
    colmap_round_trip(&bal, "bal-colmap");
    let (kermit, _) = io::read_bundler(&data("bundler-kermit/bundle.out")).unwrap();
    let back = colmap_round_trip(&kermit, "kermit-colmap");
    // Every key of the bundle file is its keypoint's POINT2D_IDX.
    assert_eq!(
        back.points.iter().map(|p| &p.track).collect::<Vec<_>>(),
        kermit.points.iter().map(|p| &p.track).collect::<Vec<_>>()
    );
    let tracks = io::read_tracks(&data("viff.xy")).unwrap();
    let ps = io::read_projections(&data("dino_Ps.mat")).unwrap();
    let seq = lieba::init::from_vgg(&tracks, &ps, 600.0).unwrap();
    colmap_round_trip(&Scene::from_kanatani(&seq.problem), "dino-colmap");
}

// -------------------------------------------------------------- Bundler

/// A bundle file's numbers, as the format lays them out.
#[derive(Debug)]
struct Bundle {
    /// f k1 k2, R (row-major), t per camera.
    cameras: Vec<[f64; 15]>,
    points: Vec<BundlePoint>,
}

/// R tolerances of [`assert_same_bundle`].
const LIEBA_R: f64 = 4.0 * f64::EPSILON;
const FILE_R: f64 = 1e-10;

#[derive(Debug)]
struct BundlePoint {
    xyz: [f64; 3],
    rgb: [u64; 3],
    /// camera, key, x, y.
    views: Vec<(u64, u64, f64, f64)>,
}

fn parse_bundle(path: &Path) -> Bundle {
    let text = std::fs::read_to_string(path).unwrap();
    assert!(text.starts_with("# Bundle file v0.3\n"), "{text}");
    let mut t = text
        .lines()
        .filter(|l| !l.starts_with('#'))
        .flat_map(|l| l.split_whitespace());
    let mut f = || -> f64 { t.next().unwrap().parse().unwrap() };
    let (nc, np) = (f() as usize, f() as usize);
    let cameras = (0..nc).map(|_| [0; 15].map(|_| f())).collect();
    let points = (0..np)
        .map(|_| {
            let xyz = [f(), f(), f()];
            let rgb = [f() as u64, f() as u64, f() as u64];
            let n = f() as usize;
            let views = (0..n).map(|_| (f() as u64, f() as u64, f(), f())).collect();
            BundlePoint { xyz, rgb, views }
        })
        .collect();
    Bundle { cameras, points }
}

/// Two bundle files hold the same: see the module documentation for what
/// is compared bit for bit. R is compared to `r_tol`: 4 ulps of 1 for the
/// orthonormal matrices lieba writes; a file's own R, printed to 11
/// digits, comes back orthonormalised (the scene holds a unit quaternion),
/// which moves it by about 1e-11.
fn assert_same_bundle(a: &Bundle, b: &Bundle, r_tol: f64, what: &str) {
    assert_eq!(a.cameras.len(), b.cameras.len(), "{what}");
    for (k, (x, y)) in a.cameras.iter().zip(&b.cameras).enumerate() {
        for i in (0..3).chain(12..15) {
            assert_eq!(
                x[i].to_bits(),
                y[i].to_bits(),
                "{what}: camera {k} number {i}"
            );
        }
        for i in 3..12 {
            assert!(
                (x[i] - y[i]).abs() <= r_tol,
                "{what}: camera {k} R {x:?} {y:?}"
            );
        }
    }
    // Each camera's largest |x|, |y|: its pixels' magnitude.
    let mut extent = vec![0.0f64; a.cameras.len()];
    for p in &a.points {
        for v in &p.views {
            extent[v.0 as usize] = extent[v.0 as usize].max(v.2.abs()).max(v.3.abs());
        }
    }
    assert_eq!(a.points.len(), b.points.len(), "{what}");
    for (j, (p, q)) in a.points.iter().zip(&b.points).enumerate() {
        assert_eq!(
            p.xyz.map(f64::to_bits),
            q.xyz.map(f64::to_bits),
            "{what}: point {j}"
        );
        assert_eq!(p.rgb, q.rgb, "{what}: point {j}");
        assert_eq!(p.views.len(), q.views.len(), "{what}: point {j}");
        for (u, v) in p.views.iter().zip(&q.views) {
            assert_eq!((u.0, u.1), (v.0, v.1), "{what}: point {j} camera and key");
            let tol = 8.0 * f64::EPSILON * (extent[u.0 as usize] + 1.0);
            assert!(
                (u.2 - v.2).abs() <= tol && (u.3 - v.3).abs() <= tol,
                "{what}: point {j}: {u:?} vs {v:?}"
            );
        }
    }
}

/// Writes the scene as a bundle file, reads it back and writes that
/// again: the two files hold the same, and the scene read back has the
/// written scene's keypoint indices on each 3-D point.
fn bundler_round_trip(scene: &Scene, name: &str) {
    let dir = scratch(name);
    let (first, second) = (dir.join("a.out"), dir.join("b.out"));
    io::write_scene(&first, Format::Bundler, scene).unwrap();
    let (back, _) = io::read_bundler(&first).unwrap();
    io::write_scene(&second, Format::Bundler, &back).unwrap();
    assert_same_bundle(&parse_bundle(&first), &parse_bundle(&second), LIEBA_R, name);
    // Point j of the file is the scene's j-th point, its keys the indices.
    assert_eq!(back.points.len(), scene.points.len(), "{name}");
    for (p, q) in scene.points.iter().zip(&back.points) {
        assert_eq!(p.track, q.track, "{name}: point {}", p.id);
        assert_eq!(p.rgb.unwrap_or([0; 3]), q.rgb.unwrap(), "{name}");
        assert_eq!(p.xyz, q.xyz, "{name}");
    }
    // The images keep their ids (camera i - 1 of the file).
    let ids = |s: &Scene| s.images.iter().map(|im| im.id).collect::<HashSet<_>>();
    assert_eq!(ids(&back), ids(scene), "{name}");
}

#[test]
fn bundler_random_scenes_read_back() {
    for seed in 0..300 {
        let mut scene = random_scene(seed, Kind::Bal);
        // Some keypoints without a 3-D point have no position (keys no
        // view uses): the bundle file has no place for them either way.
        let mut rng = Rng(seed ^ 0xB0B);
        for im in &mut scene.images {
            for kp in &mut im.keypoints {
                if kp.point3d().is_none() && rng.chance(0.5) {
                    kp.set_xy(None);
                }
            }
        }
        bundler_round_trip(&scene, &format!("bundler-{seed}"));
    }
}

#[test]
fn bundler_data_files_read_back() {
    let kermit = data("bundler-kermit/bundle.out");
    let (scene, _) = io::read_bundler(&kermit).unwrap();
    bundler_round_trip(&scene, "kermit");
    // The file itself against its rewrite: the keys are the file's. Its 2
    // unregistered cameras are at 4 and 6, before registered ones, so
    // they are written back in place.
    let dir = scratch("kermit-file");
    let out = dir.join("bundle.out");
    io::write_scene(&out, Format::Bundler, &scene).unwrap();
    assert_same_bundle(
        &parse_bundle(&kermit),
        &parse_bundle(&out),
        FILE_R,
        "kermit file",
    );
    // Through a COLMAP model (text, and binary), the keys come back too.
    for (format, name) in [(Format::Colmap, "txt"), (Format::ColmapBin, "bin")] {
        let dir = scratch(&format!("kermit-via-{name}"));
        io::write_scene(&dir.join("model"), format, &scene).unwrap();
        let (model, _) = io::read_scene(&dir.join("model"), format).unwrap();
        io::write_scene(&dir.join("again.out"), Format::Bundler, &model).unwrap();
        assert_same_bundle(
            &parse_bundle(&kermit),
            &parse_bundle(&dir.join("again.out")),
            FILE_R,
            &format!("kermit via COLMAP {name}"),
        );
    }
    // BAL and COLMAP data as bundle files.
    let (bal, _) = io::read_scene(&data("bal/dubrovnik-3-7-pre.txt"), Format::Bal).unwrap();
    bundler_round_trip(&bal, "bal-bundler");
    let maupertuis = io::read_colmap_text(&data("colmap-maupertuis")).unwrap();
    bundler_round_trip(&maupertuis, "maupertuis-bundler");
}

#[test]
fn colmap_point2d_idx_survive_a_bundle_file() {
    // COLMAP -> Bundler -> COLMAP: every observation keeps its POINT2D_IDX
    // (the keypoints between have no position in a bundle file: they come
    // back at (0, 0) without a 3-D point, and the writer says so).
    let maupertuis = io::read_colmap_text(&data("colmap-maupertuis")).unwrap();
    let dir = scratch("maupertuis-via-bundler");
    let out = dir.join("bundle.out");
    let w = io::write_scene(&out, Format::Bundler, &maupertuis).unwrap();
    assert!(
        w.iter()
            .any(|w| w.contains("keypoints without a 3-D point")),
        "{w:?}"
    );
    let (bundle, _) = io::read_bundler(&out).unwrap();
    let w = io::write_scene(&dir.join("model"), Format::Colmap, &bundle).unwrap();
    assert!(
        w.iter().any(|w| w.contains("keypoint positions invented")),
        "{w:?}"
    );
    let back = io::read_colmap_text(&dir.join("model")).unwrap();
    assert_eq!(back.points.len(), maupertuis.points.len());
    for (p, q) in maupertuis.points.iter().zip(&back.points) {
        assert_eq!(p.track, q.track, "point {}", p.id);
    }
    assert_eq!(back.images.len(), maupertuis.images.len());
    for a in &maupertuis.images {
        let b = back.images.iter().find(|b| b.id == a.id).unwrap();
        // Up to the last key on a 3-D point.
        assert!(b.keypoints.len() <= a.keypoints.len());
        for (k, (x, y)) in a.keypoints.iter().zip(&b.keypoints).enumerate() {
            assert_eq!(
                x.point3d().is_some(),
                y.point3d().is_some(),
                "image {} kp {k}",
                a.id
            );
            if y.point3d().is_none() {
                assert_eq!(y.xy(), Some([0.0, 0.0]));
            }
        }
    }
}

// ------------------------------------------------------------------ BAL

fn assert_same_bal(
    a: &lieba::Problem<lieba::BalCamera>,
    b: &lieba::Problem<lieba::BalCamera>,
    what: &str,
) {
    assert_eq!(a.observations(), b.observations(), "{what}");
    assert_eq!(
        a.points
            .iter()
            .map(|x| x.map(f64::to_bits))
            .collect::<Vec<_>>(),
        b.points
            .iter()
            .map(|x| x.map(f64::to_bits))
            .collect::<Vec<_>>(),
        "{what}"
    );
    assert_eq!(a.cameras.len(), b.cameras.len(), "{what}");
    for (k, (x, y)) in a.cameras.iter().zip(&b.cameras).enumerate() {
        let n = |c: &lieba::BalCamera| [c.f, c.k1, c.k2, c.t[0], c.t[1], c.t[2]].map(f64::to_bits);
        assert_eq!(n(x), n(y), "{what}: camera {k}");
        // The file's angle-axis vector ω is log R of the problem's R; ω
        // read back gives exp ω, which differs from R by a few ulps over
        // sin θ: log loses precision as θ → π, where R − Rᵀ vanishes (and
        // a COLMAP pose near the identity is a BAL rotation near π).
        let r = &x.r;
        let v = [r[2][1] - r[1][2], r[0][2] - r[2][0], r[1][0] - r[0][1]];
        let sin = 0.5 * (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        let tol = 4.0 * f64::EPSILON * (1.0 + 1.0 / sin);
        for i in 0..3 {
            for j in 0..3 {
                let d = (x.r[i][j] - y.r[i][j]).abs();
                assert!(
                    d <= tol,
                    "{what}: camera {k} R off by {d:e} (sin θ {sin:e})"
                );
            }
        }
    }
}

/// Writes the scene as a BAL file (its BAL problem) and reads it back.
fn bal_round_trip(scene: &Scene, name: &str) {
    let Ok((problem, _, _)) = scene.to_bal_problem() else {
        return; // no observation in front of a camera: nothing to write
    };
    let dir = scratch(name);
    let path = dir.join("problem.txt");
    io::write_scene(&path, Format::Bal, scene).unwrap();
    let (back, warnings) = io::read_bal(&path).unwrap();
    assert!(warnings.is_empty(), "{name}: {warnings:?}");
    assert_same_bal(&problem, &back, name);
}

#[test]
fn bal_random_scenes_read_back() {
    let mut written = 0;
    for seed in 0..300 {
        let scene = random_scene(seed, Kind::Bal);
        written += scene.to_bal_problem().is_ok() as usize;
        bal_round_trip(&scene, &format!("bal-{seed}"));
    }
    assert!(
        written > 100,
        "only {written} of the scenes are BAL problems"
    );
}

#[test]
fn bal_data_files_read_back() {
    for name in ["bal/dubrovnik-3-7-pre.txt", "bal/dubrovnik-1-1-pre.txt"] {
        let (problem, _) = io::read_bal(&data(name)).unwrap();
        let dir = scratch("bal-data");
        let path = dir.join("problem.txt");
        io::write_bal(&path, &problem).unwrap();
        let (back, _) = io::read_bal(&path).unwrap();
        assert_same_bal(&problem, &back, name);
        // Through a scene: the same problem up to an ulp of x + c − c.
        let (scene, _) = io::read_scene(&data(name), Format::Bal).unwrap();
        bal_round_trip(&scene, "bal-scene");
    }
    let (kermit, _) = io::read_bundler(&data("bundler-kermit/bundle.out")).unwrap();
    bal_round_trip(&kermit, "kermit-bal");
    let maupertuis = io::read_colmap_text(&data("colmap-maupertuis")).unwrap();
    bal_round_trip(&maupertuis, "maupertuis-bal");
}

// ------------------------------------------------------------------ PLY

/// The vertices of an ASCII PLY file: x y z and the colour when present.
fn parse_ply(text: &str) -> Vec<([f64; 3], Option<[u8; 3]>)> {
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("ply"));
    assert_eq!(lines.next(), Some("format ascii 1.0"));
    let (mut n, mut props) = (None, Vec::new());
    for l in lines.by_ref() {
        let w: Vec<&str> = l.split_whitespace().collect();
        match w.as_slice() {
            ["end_header"] => break,
            ["element", "vertex", k] => n = Some(k.parse::<usize>().unwrap()),
            ["property", ty, name] => props.push((ty.to_string(), name.to_string())),
            ["comment", ..] => {}
            other => panic!("unexpected header line {other:?}"),
        }
    }
    let names: Vec<&str> = props.iter().map(|p| p.1.as_str()).collect();
    assert_eq!(&names[..3], ["x", "y", "z"]);
    assert!(props[..3].iter().all(|p| p.0 == "double"));
    let colour = match &names[3..] {
        [] => false,
        ["red", "green", "blue"] => true,
        other => panic!("unexpected properties {other:?}"),
    };
    let vertices: Vec<_> = lines
        .map(|l| {
            let w: Vec<&str> = l.split_whitespace().collect();
            assert_eq!(w.len(), names.len(), "{l}");
            let x = [0, 1, 2].map(|i| w[i].parse::<f64>().unwrap());
            let c = colour.then(|| [3, 4, 5].map(|i| w[i].parse::<u8>().unwrap()));
            (x, c)
        })
        .collect();
    assert_eq!(Some(vertices.len()), n);
    vertices
}

fn ply_round_trip(scene: &Scene, name: &str) {
    let dir = scratch(name);
    let path = dir.join("points.ply");
    io::write_scene(&path, Format::Ply, scene).unwrap();
    let vertices = parse_ply(&std::fs::read_to_string(&path).unwrap());
    assert_eq!(vertices.len(), scene.points.len(), "{name}");
    let all_coloured = scene.points.iter().all(|p| p.rgb.is_some());
    for (p, (x, c)) in scene.points.iter().zip(&vertices) {
        assert_eq!(p.xyz.map(f64::to_bits), x.map(f64::to_bits), "{name}");
        assert_eq!(*c, if all_coloured { p.rgb } else { None }, "{name}");
    }
}

#[test]
fn ply_parses_back_with_the_points() {
    for seed in 0..100 {
        let mut scene = random_scene(seed, Kind::Colmap);
        if seed % 2 == 1 {
            for p in &mut scene.points {
                p.rgb = None;
            }
        }
        ply_round_trip(&scene, &format!("ply-{seed}"));
    }
    let maupertuis = io::read_colmap_text(&data("colmap-maupertuis")).unwrap();
    ply_round_trip(&maupertuis, "maupertuis-ply");
    let (kermit, _) = io::read_bundler(&data("bundler-kermit/bundle.out")).unwrap();
    ply_round_trip(&kermit, "kermit-ply");
    let (bal, _) = io::read_scene(&data("bal/dubrovnik-3-7-pre.txt"), Format::Bal).unwrap();
    ply_round_trip(&bal, "bal-ply");
}

// ---------------------------------------------------------- projections

fn same_matrices(a: &[[[f64; 4]; 3]], b: &[[[f64; 4]; 3]]) -> bool {
    a.len() == b.len()
        && a.iter().zip(b).all(|(p, q)| {
            p.iter()
                .flatten()
                .zip(q.iter().flatten())
                .all(|(x, y)| x.to_bits() == y.to_bits())
        })
}

#[test]
fn projections_as_a_directory_of_p_files_read_back() {
    let ps = io::read_projections(&data("dino_Ps.mat")).unwrap();
    assert_eq!(ps.len(), 36);
    // One file per frame, shortest round-trip numbers, in both of Rust's
    // forms (and a name that sorts after the frames, not a .P file).
    for (form, fmt) in [
        ("exp", (|v: f64| format!("{v:e}")) as fn(f64) -> String),
        ("plain", |v: f64| format!("{v}")),
    ] {
        let dir = scratch(&format!("p-files-{form}"));
        for (k, p) in ps.iter().enumerate() {
            let text: String = p.iter().map(|row| row.map(fmt).join(" ") + "\n").collect();
            std::fs::write(dir.join(format!("viff.{k:03}.P")), text).unwrap();
        }
        std::fs::write(dir.join("zz-notes.txt"), "not a matrix\n").unwrap();
        let back = io::read_projections(&dir).unwrap();
        assert!(same_matrices(&back, &ps), "{form}");
        // The stacked text file of the same matrices reads the same.
        let stacked: String = ps
            .iter()
            .flat_map(|p| p.iter().map(|row| row.map(fmt).join(" ") + "\n"))
            .collect();
        let (bytes, path) = (stacked.as_bytes(), dir.join("stacked.txt"));
        assert!(same_matrices(
            &io::parse_projections(&path, bytes).unwrap(),
            &ps
        ));
    }
}

#[test]
fn written_reconstruction_projections_read_back() {
    let tracks = io::read_tracks(&data("viff.xy")).unwrap();
    let ps = io::read_projections(&data("dino_Ps.mat")).unwrap();
    let seq = lieba::init::from_vgg(&tracks, &ps, 600.0).unwrap();
    let dir = scratch("reconstruction");
    io::write_reconstruction(&dir, &seq.problem, &seq.track_rows).unwrap();
    let back = io::read_projections(&dir.join("projections.txt")).unwrap();
    let want: Vec<[[f64; 4]; 3]> = seq
        .problem
        .cameras
        .iter()
        .map(|c| c.projection_matrix(1.0))
        .collect();
    assert!(same_matrices(&back, &want));
    let ply = parse_ply(&std::fs::read_to_string(dir.join("points.ply")).unwrap());
    assert_eq!(ply.len(), seq.problem.points.len());
    for (x, (y, c)) in seq.problem.points.iter().zip(&ply) {
        assert_eq!(x.map(f64::to_bits), y.map(f64::to_bits));
        assert!(c.is_none());
    }
}
