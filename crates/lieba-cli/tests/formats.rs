//! `lieba convert` and `lieba solve` on the field's formats, end to end:
//! conversions that round trip, models solved and written back in their
//! own format, and bad files refused with the file and place named.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../data")
        .join(name)
}

fn lieba(args: &[&Path]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_lieba"))
        .args(args)
        .output()
        .unwrap()
}

fn ok(o: Output) -> Output {
    assert!(
        o.status.success(),
        "stdout: {}\nstderr: {}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    o
}

/// The error line of a failed run (exit code 1, no panic).
fn fails(o: Output) -> String {
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    err
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("lieba-cli-formats-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn p(s: &str) -> &Path {
    Path::new(s)
}

fn close(a: f64, b: f64, rel: f64) -> bool {
    (a - b).abs() <= rel * a.abs().max(b.abs()).max(1.0)
}

#[test]
fn bal_to_colmap_to_bal_is_the_same_problem() {
    let d = scratch("bal-colmap");
    let bal = data("bal/dubrovnik-3-7-pre.txt");
    let model = d.join("model");
    let back = d.join("back.txt");
    ok(lieba(&[p("convert"), &bal, &model, p("--to"), p("colmap")]));
    assert!(model.join("cameras.txt").is_file() && model.join("points3D.txt").is_file());
    ok(lieba(&[p("convert"), &model, &back]));
    let (a, _) = lieba::io::read_bal(&bal).unwrap();
    let (b, _) = lieba::io::read_bal(&back).unwrap();
    assert_eq!(
        (a.num_cameras(), a.num_points(), a.num_observations()),
        (b.num_cameras(), b.num_points(), b.num_observations())
    );
    // Points are printed exactly; observations and cameras pass through
    // x + cx − cx and a quaternion, which may move them by an ulp or so.
    assert_eq!(a.points, b.points);
    for (x, y) in a.observations().iter().zip(b.observations()) {
        assert_eq!((x.camera, x.point), (y.camera, y.point));
        for i in 0..2 {
            assert!(close(x.xy[i], y.xy[i], 1e-13), "{x:?} vs {y:?}");
        }
    }
    for (x, y) in a.cameras.iter().zip(&b.cameras) {
        for (u, v) in x.to_params().iter().zip(y.to_params()) {
            assert!(close(*u, v, 1e-12), "{x:?} vs {y:?}");
        }
    }
    let (ea, eb) = (
        a.sum_squared_residuals().unwrap(),
        b.sum_squared_residuals().unwrap(),
    );
    assert!(close(ea, eb, 1e-10), "{ea} vs {eb}");
}

#[test]
fn colmap_text_to_binary_to_text_is_unchanged() {
    let d = scratch("colmap-bin");
    let src = data("colmap-maupertuis");
    let (bin, txt, direct) = (d.join("bin"), d.join("txt"), d.join("direct"));
    ok(lieba(&[
        p("convert"),
        &src,
        &bin,
        p("--to"),
        p("colmap-bin"),
    ]));
    assert!(bin.join("images.bin").is_file());
    // An existing binary model directory names its own format.
    ok(lieba(&[p("convert"), &bin, &txt, p("--to"), p("colmap")]));
    ok(lieba(&[
        p("convert"),
        &src,
        &direct,
        p("--to"),
        p("colmap"),
    ]));
    for f in ["cameras.txt", "images.txt", "points3D.txt"] {
        let a = std::fs::read_to_string(txt.join(f)).unwrap();
        assert_eq!(a, std::fs::read_to_string(direct.join(f)).unwrap(), "{f}");
    }
    let original = lieba::io::read_colmap_text(&src).unwrap();
    assert_eq!(lieba::io::read_colmap_text(&txt).unwrap(), original);
    assert_eq!(lieba::io::read_colmap_binary(&bin).unwrap(), original);
}

#[test]
fn solve_writes_colmap_models_back_in_their_format() {
    let d = scratch("solve-colmap");
    let src = data("colmap-maupertuis");
    let bin = d.join("bin");
    ok(lieba(&[
        p("convert"),
        &src,
        &bin,
        p("--to"),
        p("colmap-bin"),
    ]));
    let before = lieba::io::read_colmap_text(&src).unwrap();
    for (input, check_txt) in [(src.clone(), true), (bin.clone(), false)] {
        let out = d.join(if check_txt { "out-txt" } else { "out-bin" });
        let o = ok(lieba(&[
            p("solve"),
            &input,
            p("--quiet"),
            p("--output"),
            &out,
        ]));
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains("camera 1 (4 images)"), "{err}");
        let after = if check_txt {
            lieba::io::read_colmap_text(&out).unwrap()
        } else {
            lieba::io::read_colmap_binary(&out).unwrap()
        };
        assert!(out.join("points.ply").is_file());
        // Same ids, names and tracks; moved poses; the minimised cost lower.
        assert_eq!(after.images.len(), before.images.len());
        for (a, b) in after.images.iter().zip(&before.images) {
            assert_eq!((a.id, &a.name, &a.keypoints), (b.id, &b.name, &b.keypoints));
        }
        assert_ne!(after.images[0].t, before.images[0].t);
        let e = |s: &lieba::io::Scene| {
            let (pr, _, _) = s.to_bal_problem().unwrap();
            pr.sum_squared_residuals().unwrap()
        };
        assert!(e(&after) < e(&before), "{} vs {}", e(&after), e(&before));
    }
}

#[test]
fn solve_and_convert_bundler() {
    let d = scratch("bundler");
    let src = data("bundler-kermit/bundle.out");
    let out = d.join("solved");
    let o = ok(lieba(&[
        p("solve"),
        &src,
        p("--quiet"),
        p("--output"),
        &out,
    ]));
    assert!(String::from_utf8_lossy(&o.stderr).contains("not registered (f = 0)"));
    let (s, _) = lieba::io::read_bundler(&out.join("bundle.out")).unwrap();
    assert_eq!((s.images.len(), s.points.len()), (9, 634));
    // PLY with the file's colours.
    let ply = d.join("kermit.ply");
    ok(lieba(&[p("convert"), &src, &ply]));
    let text = std::fs::read_to_string(&ply).unwrap();
    assert!(text.contains("element vertex 634\n"), "{text}");
    assert!(text.contains("property uchar red\n"));
    assert_eq!(text.lines().count(), 11 + 634);
    // Bundler -> COLMAP -> Bundler keeps the numbering and the cost.
    let model = d.join("model");
    let again = d.join("again.out");
    ok(lieba(&[p("convert"), &src, &model, p("--to"), p("colmap")]));
    ok(lieba(&[p("convert"), &model, &again]));
    let head: Vec<String> = std::fs::read_to_string(&again)
        .unwrap()
        .lines()
        .take(2)
        .map(String::from)
        .collect();
    assert_eq!(head, ["# Bundle file v0.3", "11 634"]);
}

#[test]
fn bad_files_exit_non_zero_naming_file_and_place() {
    let d = scratch("bad");
    let src = data("colmap-maupertuis");
    // Text: a bad number in images.txt.
    let txt = d.join("txt");
    std::fs::create_dir_all(&txt).unwrap();
    for f in ["cameras.txt", "points3D.txt"] {
        std::fs::copy(src.join(f), txt.join(f)).unwrap();
    }
    let images = std::fs::read_to_string(src.join("images.txt")).unwrap();
    std::fs::write(
        txt.join("images.txt"),
        images.replacen("0.860298", "0.86x", 1),
    )
    .unwrap();
    let err = fails(lieba(&[p("convert"), &txt, &d.join("o.txt")]));
    assert!(
        err.contains("images.txt: line 5: QW '0.86x' is not a number"),
        "{err}"
    );
    let err = fails(lieba(&[p("solve"), &txt]));
    assert!(err.contains("images.txt: line 5"), "{err}");
    // Unknown camera model.
    std::fs::write(txt.join("images.txt"), &images).unwrap();
    std::fs::write(txt.join("cameras.txt"), "1 KANNALA 10 10 1 2 3\n").unwrap();
    let err = fails(lieba(&[p("solve"), &txt]));
    assert!(
        err.contains("cameras.txt: line 1: unknown camera model 'KANNALA'"),
        "{err}"
    );
    // A supported file with a model lieba cannot solve.
    std::fs::write(
        txt.join("cameras.txt"),
        "1 OPENCV 1919 1079 1 1 1 1 0 0 0 0\n",
    )
    .unwrap();
    let err = fails(lieba(&[p("solve"), &txt]));
    assert!(
        err.contains("camera 1: model OPENCV has no BAL equivalent"),
        "{err}"
    );
    // Binary: truncated points3D.bin.
    let bin = d.join("bin");
    ok(lieba(&[
        p("convert"),
        &src,
        &bin,
        p("--to"),
        p("colmap-bin"),
    ]));
    let pts = std::fs::read(bin.join("points3D.bin")).unwrap();
    std::fs::write(bin.join("points3D.bin"), &pts[..pts.len() / 2]).unwrap();
    let err = fails(lieba(&[p("convert"), &bin, &d.join("o.txt")]));
    assert!(err.contains("points3D.bin: byte "), "{err}");
    // Bundler: a dangling camera index.
    let bundle = std::fs::read_to_string(data("bundler-kermit/bundle.out")).unwrap();
    let mut lines: Vec<String> = bundle.lines().map(String::from).collect();
    // Line 60 is the view list of point 0 (2 + 11 × 5 cameras + 2).
    let v: Vec<&str> = lines[59].split_whitespace().collect();
    let edited = format!("{} 99 {}", v[0], v[2..].join(" "));
    lines[59] = edited;
    let bad = d.join("bad.out");
    std::fs::write(&bad, lines.join("\n")).unwrap();
    let err = fails(lieba(&[p("convert"), &bad, &d.join("o.txt")]));
    assert!(
        err.contains("bad.out: line 60: view 0 of point 0 names camera 99; there are 11"),
        "{err}"
    );
    // Writing PLY-only, reading PLY.
    let err = fails(lieba(&[p("solve"), &d.join("x.ply")]));
    assert!(err.contains("nothing to adjust"), "{err}");
    let err = fails(lieba(&[p("convert"), &src, &d.join("noext")]));
    assert!(err.contains("pass --to"), "{err}");
}

#[test]
fn vgg_sequence_converts_to_a_colmap_model_that_reprojects_the_same() {
    // The dinosaur's initial reconstruction (Appendix A/B) as a COLMAP model:
    // its reprojection error must be the initial cost lieba solves from,
    // ½Σρ² = 94489.215402 px² over 16432 observations.
    let d = scratch("vgg-colmap");
    let model = d.join("model");
    ok(lieba(&[
        p("convert"),
        &data("viff.xy"),
        &model,
        p("--projections"),
        &data("dino_Ps.mat"),
        p("--to"),
        p("colmap"),
    ]));
    let (scene, _) = lieba::io::read_scene(&model, lieba::io::Format::Colmap).unwrap();
    assert_eq!((scene.images.len(), scene.points.len()), (36, 4983));
    assert!(scene
        .cameras
        .iter()
        .all(|c| c.model == lieba::io::ColmapModel::SimplePinhole));
    let r = scene.reprojection().unwrap();
    assert_eq!(r.count, 16432);
    let half_sse = 0.5 * r.rms * r.rms * r.count as f64;
    assert!(close(half_sse, 94489.215402, 1e-9), "{half_sse}");
}

#[test]
fn a_text_model_is_not_written_beside_a_binary_one() {
    let d = scratch("two-models");
    let model = d.join("model");
    let maupertuis = data("colmap-maupertuis");
    ok(lieba(&[
        p("convert"),
        &maupertuis,
        &model,
        p("--to"),
        p("colmap-bin"),
    ]));
    let err = fails(lieba(&[
        p("convert"),
        &maupertuis,
        &model,
        p("--to"),
        p("colmap"),
    ]));
    assert!(err.contains("holds a COLMAP model in .bin files"), "{err}");
    assert!(!model.join("cameras.txt").exists());
    // The same encoding again is an ordinary overwrite.
    ok(lieba(&[
        p("convert"),
        &maupertuis,
        &model,
        p("--to"),
        p("colmap-bin"),
    ]));
}
