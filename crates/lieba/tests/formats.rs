//! The field's formats against published figures: the COLMAP "Maupertuis"
//! model and Bundler's "kermit" example (data/*/README.txt), read, converted,
//! solved and written back.

#[path = "common/scratch.rs"]
mod scratch;
use lieba::io::{self, Scene};
use scratch::{scratch_dir, Scratch};
use std::path::{Path, PathBuf};

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../data")
        .join(name)
}

fn scratch(name: &str) -> Scratch {
    scratch_dir("lieba-formats", name)
}

fn maupertuis() -> Scene {
    io::read_colmap_text(&data("colmap-maupertuis")).unwrap()
}

#[test]
fn maupertuis_reads_with_the_readme_figures() {
    let s = maupertuis();
    assert_eq!(s.cameras.len(), 1);
    let c = &s.cameras[0];
    assert_eq!(
        (c.id, c.model, c.width, c.height),
        (1, io::ColmapModel::SimplePinhole, 1919, 1079)
    );
    assert_eq!(c.params, vec![1847.53, 959.5, 539.5]);
    assert_eq!(s.images.len(), 4);
    let keypoints: usize = s.images.iter().map(|i| i.keypoints.len()).sum();
    assert_eq!(keypoints, 24010);
    assert_eq!(s.points.len(), 1039);
    let track: usize = s.points.iter().map(|p| p.track.len()).sum();
    assert_eq!(track, 3355);
    let r = s.reprojection().unwrap();
    eprintln!("maupertuis: {r:?}");
    assert_eq!(r.count, 3355);
    assert!((r.rms - 0.490).abs() < 0.0005, "rms {}", r.rms);
    // 0.34647 here: the README's 0.347 is to within its last digit.
    assert!((r.mean - 0.347).abs() < 0.001, "mean {}", r.mean);
    assert!((r.max - 3.04).abs() < 0.005, "max {}", r.max);
}

#[test]
fn maupertuis_text_binary_text_keeps_every_bit() {
    let s = maupertuis();
    let bin = scratch("maupertuis-bin");
    io::write_colmap_binary(&bin, &s).unwrap();
    let b = io::read_colmap_binary(&bin).unwrap();
    // Text numbers parse to f64s that binary stores as they are.
    assert_eq!(b, s);
    let bin2 = scratch("maupertuis-bin2");
    io::write_colmap_binary(&bin2, &b).unwrap();
    for f in ["cameras.bin", "images.bin", "points3D.bin"] {
        assert_eq!(
            std::fs::read(bin.join(f)).unwrap(),
            std::fs::read(bin2.join(f)).unwrap(),
            "{f}"
        );
    }
    let txt = scratch("maupertuis-txt");
    io::write_colmap_text(&txt, &b).unwrap();
    assert_eq!(io::read_colmap_text(&txt).unwrap(), s);
    // The written text has the file's numbers as printed.
    let cams = std::fs::read_to_string(txt.join("cameras.txt")).unwrap();
    assert!(
        cams.contains("\n1 SIMPLE_PINHOLE 1919 1079 1847.53 959.5 539.5\n"),
        "{cams}"
    );
    assert!(io::Format::guess_input(&bin).unwrap() == io::Format::ColmapBin);
    assert!(io::Format::guess_input(&txt).unwrap() == io::Format::Colmap);
}

#[test]
fn maupertuis_solves_and_writes_back() {
    let s = maupertuis();
    let before = s.reprojection().unwrap();
    let (mut problem, mapping, warnings) = s.to_bal_problem().unwrap();
    eprintln!("warnings: {warnings:?}");
    // One SIMPLE_PINHOLE camera shared by the 4 images: f held fixed.
    assert!(
        warnings.iter().any(|w| w.contains("camera 1 (4 images)")),
        "{warnings:?}"
    );
    assert_eq!(problem.num_cameras(), 4);
    assert_eq!(problem.num_points(), 1039);
    for c in 0..4 {
        assert_eq!(problem.fixed()[c], (1 << 6) | (1 << 7) | (1 << 8));
    }
    let e0 = problem.sum_squared_residuals().unwrap();
    lieba::solve(&mut problem, &lieba::Options::default()).unwrap();
    let e1 = problem.sum_squared_residuals().unwrap();
    eprintln!("maupertuis SSE {e0} -> {e1}");
    assert!(e1 <= e0, "{e1} > {e0}");
    let mut solved = s.clone();
    solved.apply_bal_solution(&problem, &mapping).unwrap();
    // Ids, names, colours and keypoints without 3-D points are kept.
    assert_eq!(solved.cameras, s.cameras);
    for (a, b) in solved.images.iter().zip(&s.images) {
        assert_eq!((a.id, &a.name, a.camera_id), (b.id, &b.name, b.camera_id));
        assert_eq!(a.keypoints, b.keypoints);
    }
    for (a, b) in solved.points.iter().zip(&s.points) {
        assert_eq!((a.id, a.rgb, &a.track), (b.id, b.rgb, &b.track));
    }
    let dir = scratch("maupertuis-solved");
    io::write_colmap_text(&dir, &solved).unwrap();
    let back = io::read_colmap_text(&dir).unwrap();
    assert_eq!(back, solved);
    let after = back.reprojection().unwrap();
    eprintln!("maupertuis before {before:?}\n           after  {after:?}");
    // What was minimised, read back from the written model: the RMS over
    // the problem's observations (5 pairs of keypoints on one point merged
    // into their mean) is lower than before.
    let (p2, _, _) = back.to_bal_problem().unwrap();
    let n = p2.num_observations() as f64;
    let e2 = p2.sum_squared_residuals().unwrap();
    assert!((e2 - e1).abs() < 1e-9 * e1, "{e2} vs {e1}");
    let (rms0, rms1) = ((e0 / n).sqrt(), (e2 / n).sqrt());
    eprintln!("maupertuis problem RMS {rms0} -> {rms1}");
    assert!(rms1 <= rms0, "{rms1} > {rms0}");
    // The scene's RMS counts both keypoints of a merged pair, which the
    // problem weights once: it may differ, but not by more than 1e-4 px.
    assert!(
        (after.rms - before.rms).abs() < 1e-4,
        "{after:?} vs {before:?}"
    );
}

fn kermit() -> (Scene, Vec<String>) {
    io::read_bundler(&data("bundler-kermit/bundle.out")).unwrap()
}

#[test]
fn kermit_reads_with_the_readme_figures() {
    let (s, warnings) = kermit();
    assert_eq!(warnings.len(), 1, "{warnings:?}");
    assert!(
        warnings[0].contains("2 of the 11 cameras are not registered"),
        "{warnings:?}"
    );
    assert_eq!(s.images.len(), 9);
    assert_eq!(s.points.len(), 634);
    let track: usize = s.points.iter().map(|p| p.track.len()).sum();
    assert_eq!(track, 2039);
    let r = s.reprojection().unwrap();
    eprintln!("kermit: {r:?}");
    assert_eq!(r.count, 2039);
    assert!((r.rms - 0.49).abs() < 0.005, "{r:?}");
    let (problem, _, w) = s.to_bal_problem().unwrap();
    assert!(w.is_empty(), "{w:?}");
    let half_sse = 0.5 * problem.sum_squared_residuals().unwrap();
    assert!((half_sse - 247.94).abs() < 0.005, "{half_sse}");
    // The colours are the file's.
    assert!(s.points.iter().all(|p| p.rgb.is_some()));
}

#[test]
fn kermit_is_converged() {
    let (s, _) = kermit();
    let (mut problem, mapping, _) = s.to_bal_problem().unwrap();
    // Bundler's own adjustment pulls k1, k2 towards 0 (a prior lieba does
    // not have), so with the intrinsics held the poses and points must be
    // at the minimum already.
    let mut held = problem.clone();
    for c in 0..held.num_cameras() {
        for k in 6..9 {
            held.fix(c, k).unwrap();
        }
    }
    let h0 = 0.5 * held.sum_squared_residuals().unwrap();
    lieba::solve(&mut held, &lieba::Options::default()).unwrap();
    let h1 = 0.5 * held.sum_squared_residuals().unwrap();
    eprintln!("kermit, f k1 k2 held: 0.5 SSE {h0} -> {h1}");
    assert!(h1 <= h0 && h0 - h1 < 1e-6 * h0, "{h0} -> {h1}");
    let e0 = 0.5 * problem.sum_squared_residuals().unwrap();
    let summary = lieba::solve(&mut problem, &lieba::Options::default()).unwrap();
    let e1 = 0.5 * problem.sum_squared_residuals().unwrap();
    eprintln!(
        "kermit: 0.5 SSE {e0} -> {e1} in {} iterations",
        summary.iterations
    );
    // Freeing f, k1, k2 lowers it by about 3 % (247.94 -> 240.82).
    assert!(e1 <= e0 && e1 > 0.95 * e0, "{e0} -> {e1}");
    let mut solved = s.clone();
    solved.apply_bal_solution(&problem, &mapping).unwrap();
    let dir = scratch("kermit");
    let out = dir.join("bundle.out");
    io::write_bundler(&out, &solved).unwrap();
    let (back, w) = io::read_bundler(&out).unwrap();
    assert_eq!(
        w.len(),
        1,
        "the 2 unregistered cameras stay in place: {w:?}"
    );
    let (p2, _, _) = back.to_bal_problem().unwrap();
    let e2 = 0.5 * p2.sum_squared_residuals().unwrap();
    assert!((e2 - e1).abs() < 1e-6 * e1, "{e2} vs {e1}");
}
