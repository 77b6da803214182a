//! `lieba convert` and `lieba solve` on the field's formats, end to end:
//! conversions that round trip, models solved and written back in their
//! own format, and bad files refused with the file and place named.

use std::path::{Path, PathBuf};
use std::process::Output;
mod common;
use common::{lieba, scratch};

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../data")
        .join(name)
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
        // The camera shared by the 4 images is refined (its focal length),
        // its principal point held as COLMAP holds it, and the summary says so.
        let summary = String::from_utf8_lossy(&o.stdout);
        assert!(
            summary.contains("held         principal point (cx, cy)"),
            "{summary}"
        );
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
        assert_ne!(after.cameras[0].params[0], before.cameras[0].params[0]);
        assert_eq!(after.cameras[0].params[1..], before.cameras[0].params[1..]);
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
    // A parameter count that does not match the model.
    std::fs::write(
        txt.join("cameras.txt"),
        "1 OPENCV 1919 1079 1847 1847 959.5 539.5 0 0 0\n",
    )
    .unwrap();
    let err = fails(lieba(&[p("solve"), &txt]));
    assert!(
        err.contains("cameras.txt: line 1: the line ends where parameter 8 of the 8 of OPENCV"),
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

/// The (camera, key) pairs of every view of a bundle file, point by point.
fn bundle_keys(path: &Path) -> Vec<Vec<(u64, u64)>> {
    let text = std::fs::read_to_string(path).unwrap();
    let t: Vec<&str> = text
        .lines()
        .filter(|l| !l.starts_with('#'))
        .flat_map(|l| l.split_whitespace())
        .collect();
    let int = |i: usize| t[i].parse::<f64>().unwrap() as u64;
    let (nc, np) = (int(0) as usize, int(1) as usize);
    let mut i = 2 + 15 * nc;
    (0..np)
        .map(|_| {
            i += 6;
            let n = int(i) as usize;
            i += 1;
            let views = (0..n)
                .map(|v| (int(i + 4 * v), int(i + 4 * v + 1)))
                .collect();
            i += 4 * n;
            views
        })
        .collect()
}

#[test]
fn bundler_keys_survive_solve_and_colmap() {
    let d = scratch("keys");
    let src = data("bundler-kermit/bundle.out");
    let keys = bundle_keys(&src);
    assert_eq!(keys.iter().map(Vec::len).sum::<usize>(), 2039);
    // lieba solve X.out --output writes the file's keys back.
    let out = d.join("solved");
    ok(lieba(&[
        p("solve"),
        &src,
        p("--quiet"),
        p("--output"),
        &out,
    ]));
    assert_eq!(bundle_keys(&out.join("bundle.out")), keys);
    // Bundler -> COLMAP (text or binary) -> Bundler: each key is its
    // keypoint's POINT2D_IDX on the way.
    for to in ["colmap", "colmap-bin"] {
        let model = d.join(format!("model-{to}"));
        let again = d.join(format!("again-{to}.out"));
        let o = ok(lieba(&[p("convert"), &src, &model, p("--to"), p(to)]));
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains("keypoint positions invented"), "{err}");
        ok(lieba(&[p("convert"), &model, &again]));
        assert_eq!(bundle_keys(&again), keys, "{to}");
        let (scene, _) = lieba::io::read_scene(
            &model,
            if to == "colmap" {
                lieba::io::Format::Colmap
            } else {
                lieba::io::Format::ColmapBin
            },
        )
        .unwrap();
        // Point j + 1's track lists camera c as image c + 1, key k as k.
        for (j, views) in keys.iter().enumerate() {
            let track: Vec<(u64, u64)> = scene.points[j]
                .track
                .iter()
                .map(|t| (u64::from(t.image_id) - 1, u64::from(t.keypoint)))
                .collect();
            assert_eq!(&track, views, "point {j}");
        }
    }
    // COLMAP -> Bundler -> COLMAP keeps POINT2D_IDX.
    let maupertuis = data("colmap-maupertuis");
    let (b, back) = (d.join("m.out"), d.join("m-back"));
    ok(lieba(&[p("convert"), &maupertuis, &b]));
    ok(lieba(&[p("convert"), &b, &back, p("--to"), p("colmap")]));
    let before = lieba::io::read_colmap_text(&maupertuis).unwrap();
    let after = lieba::io::read_colmap_text(&back).unwrap();
    for (x, y) in before.points.iter().zip(&after.points) {
        assert_eq!(x.track, y.track);
    }
}

#[test]
fn conversions_say_what_they_invent_and_leave_out() {
    let d = scratch("invented");
    let stderr = |o: Output| String::from_utf8_lossy(&ok(o).stderr).into_owned();
    let bal = data("bal/dubrovnik-3-7-pre.txt");
    let bundle = data("bundler-kermit/bundle.out");
    let maupertuis = data("colmap-maupertuis");
    // BAL -> COLMAP: sizes, names, POINT2D_IDX, cameras and ids, colours.
    let err = stderr(lieba(&[
        p("convert"),
        &bal,
        &d.join("bal-model"),
        p("--to"),
        p("colmap"),
    ]));
    for needle in [
        "image sizes invented for the COLMAP model (a BAL file has none): 2⌈max |x|⌉ × 2⌈max |y|⌉",
        "image names invented for the COLMAP model (a BAL file has none): camera00000",
        "keypoint indices (POINT2D_IDX) invented",
        "camera models and ids invented",
        "colours invented for the COLMAP model (a BAL file has none): 0 0 0 for all 7 3-D points",
    ] {
        assert!(err.contains(needle), "{needle}\n{err}");
    }
    // BAL -> Bundler: keys and colours.
    let err = stderr(lieba(&[p("convert"), &bal, &d.join("bal.out")]));
    assert!(err.contains("keys invented for the bundle file"), "{err}");
    assert!(
        err.contains("colours invented for the bundle file"),
        "{err}"
    );
    assert!(!err.contains("image sizes"), "{err}");
    // Bundler -> COLMAP: sizes, names, positions of unused keys; the keys
    // and colours are the file's.
    let err = stderr(lieba(&[
        p("convert"),
        &bundle,
        &d.join("bundle-model"),
        p("--to"),
        p("colmap-bin"),
    ]));
    assert!(err.contains("image sizes invented"), "{err}");
    assert!(err.contains("image names invented"), "{err}");
    assert!(err.contains("keypoint positions invented"), "{err}");
    assert!(!err.contains("keypoint indices"), "{err}");
    assert!(!err.contains("colours invented"), "{err}");
    // Bundler -> Bundler: only the unregistered cameras.
    let err = stderr(lieba(&[p("convert"), &bundle, &d.join("same.out")]));
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(
        err.contains("2 of the 11 cameras are not registered"),
        "{err}"
    );
    // COLMAP -> COLMAP: nothing invented, nothing lost, nothing said.
    let err = stderr(lieba(&[
        p("convert"),
        &maupertuis,
        &d.join("bin"),
        p("--to"),
        p("colmap-bin"),
    ]));
    assert_eq!(err, "");
    // COLMAP -> Bundler and BAL: what they cannot hold, named.
    let err = stderr(lieba(&[p("convert"), &maupertuis, &d.join("m.out")]));
    assert!(
        err.contains("a bundle file cannot hold the image names (03.jpg"),
        "{err}"
    );
    assert!(err.contains("image sizes and principal points"), "{err}");
    let o = ok(lieba(&[p("convert"), &maupertuis, &d.join("m.txt")]));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("a BAL file cannot hold the image names"),
        "{err}"
    );
    assert!(err.contains("the colours of 1039 3-D points"), "{err}");
    // One shared camera is one.
    assert!(
        err.contains("1 camera is shared by several images; its f, k1, k2 are held fixed"),
        "{err}"
    );
    assert!(
        String::from_utf8_lossy(&o.stdout).contains(": 1 camera, 4 images, 1039 points"),
        "{}",
        String::from_utf8_lossy(&o.stdout)
    );
    // VGG -> COLMAP: sizes, names, indices, ids, colours.
    let err = stderr(lieba(&[
        p("convert"),
        &data("viff.xy"),
        &d.join("vgg-model"),
        p("--projections"),
        &data("dino_Ps.mat"),
        p("--to"),
        p("colmap"),
    ]));
    for needle in [
        "image sizes invented for the COLMAP model (a VGG sequence has none)",
        "image names invented for the COLMAP model (a VGG sequence has none): frame000",
        "keypoint indices (POINT2D_IDX) invented",
        "colours invented",
    ] {
        assert!(err.contains(needle), "{needle}\n{err}");
    }
}

#[test]
fn convert_refuses_to_overwrite_its_input() {
    let d = scratch("overwrite");
    let b = d.join("b.out");
    std::fs::copy(data("bundler-kermit/bundle.out"), &b).unwrap();
    let original = std::fs::read(&b).unwrap();
    std::os::unix::fs::symlink(&b, d.join("link.out")).unwrap();
    std::fs::create_dir_all(d.join("sub")).unwrap();
    for out in [
        b.clone(),
        d.join(".").join("b.out"),
        d.join("sub/../b.out"),
        d.join("link.out"),
    ] {
        let err = fails(lieba(&[p("convert"), &b, &out]));
        assert!(
            err.contains("is the input") && err.contains("choose another output"),
            "{err}"
        );
    }
    assert_eq!(std::fs::read(&b).unwrap(), original);
    // Refused before reading: a file that is no format at all gets the
    // same answer, not a parse error.
    let junk = d.join("junk.txt");
    std::fs::write(&junk, "junk\n").unwrap();
    let err = fails(lieba(&[p("convert"), &junk, &junk, p("--to"), p("bal")]));
    assert!(err.contains("is the input"), "{err}");
    assert_eq!(std::fs::read_to_string(&junk).unwrap(), "junk\n");
    // A COLMAP model into its own directory, in either encoding.
    let model = d.join("model");
    ok(lieba(&[
        p("convert"),
        &data("colmap-maupertuis"),
        &model,
        p("--to"),
        p("colmap"),
    ]));
    let images = std::fs::read(model.join("images.txt")).unwrap();
    for to in ["colmap", "colmap-bin"] {
        let err = fails(lieba(&[p("convert"), &model, &model, p("--to"), p(to)]));
        assert!(err.contains("is the input"), "{err}");
    }
    // A file of the model as the output.
    let err = fails(lieba(&[
        p("convert"),
        &model,
        &model.join("points3D.txt"),
        p("--to"),
        p("bal"),
    ]));
    assert!(err.contains("is the input"), "{err}");
    assert_eq!(std::fs::read(model.join("images.txt")).unwrap(), images);
    // A points cloud beside the model is not an input.
    ok(lieba(&[p("convert"), &model, &model.join("points.ply")]));
    // The projections are an input too.
    let ps = d.join("ps.txt");
    std::fs::copy(data("dino_Ps_108x4.txt"), &ps).unwrap();
    let err = fails(lieba(&[
        p("convert"),
        &data("viff.xy"),
        &ps,
        p("--projections"),
        &ps,
        p("--to"),
        p("bal"),
    ]));
    assert!(err.contains("is the input"), "{err}");
}

#[test]
fn an_empty_input_is_an_empty_file() {
    let d = scratch("empty");
    for (name, content) in [("empty.txt", ""), ("blank.out", " \n\n")] {
        let f = d.join(name);
        std::fs::write(&f, content).unwrap();
        for args in [
            vec![p("convert"), &f, &d.join("o.out")],
            vec![p("solve"), &f],
        ] {
            let err = fails(lieba(&args));
            assert!(err.contains(&format!("{name}: empty file")), "{err}");
            assert!(!err.contains("cannot tell"), "{err}");
        }
    }
    // Named as a bundle file, the reader says it too.
    let f = d.join("empty.txt");
    let err = fails(lieba(&[
        p("convert"),
        &f,
        &d.join("o.txt"),
        p("--from"),
        p("bundler"),
    ]));
    assert!(err.contains("empty file"), "{err}");
}

#[test]
fn solve_refuses_to_write_over_its_input() {
    let dir = scratch("solve-over");
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data");
    let bundle = dir.join("bundle.out");
    std::fs::copy(root.join("bundler-kermit/bundle.out"), &bundle).unwrap();
    let before = std::fs::read(&bundle).unwrap();
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_lieba"))
        .args(["solve", "--quiet", "--output"])
        .arg(&dir)
        .arg(&bundle)
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("would overwrite what is read"), "{err}");
    assert!(o.stdout.is_empty(), "refused before solving");
    assert_eq!(std::fs::read(&bundle).unwrap(), before);
}

/// An observation too large for a COLMAP keypoint (x plus half the image
/// would overflow) is left out with a warning, and what is written is
/// finite and reads back.
#[test]
fn bal_observations_beyond_1e300_px_are_left_out_of_a_colmap_model() {
    let d = scratch("bal-huge");
    let text = std::fs::read_to_string(data("bal/dubrovnik-3-7-pre.txt")).unwrap();
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    let first = lines.iter().position(|l| l.starts_with("0 0")).unwrap();
    lines[first] = "0 0     -1.7e308 3.871200e+02".into();
    let bal = d.join("huge.txt");
    std::fs::write(&bal, lines.join("\n") + "\n").unwrap();
    let model = d.join("model");
    let o = ok(lieba(&[p("convert"), &bal, &model, p("--to"), p("colmap")]));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("beyond ±1e300 px is left out"), "{err}");
    let images = std::fs::read_to_string(model.join("images.txt")).unwrap();
    let cameras = std::fs::read_to_string(model.join("cameras.txt")).unwrap();
    for t in [&images, &cameras] {
        assert!(!t.contains("inf") && !t.contains("NaN"), "{t}");
    }
    ok(lieba(&[p("convert"), &model, &d.join("back.txt")]));
}
