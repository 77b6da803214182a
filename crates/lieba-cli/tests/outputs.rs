//! Nothing lost: no output replaces an input (through symbolic links and
//! `..`), outputs are checked before the solve, a failed output does not
//! cost the others, and a COLMAP model is written as one unit (a writer
//! killed at any instant leaves the old model or the new one, never a mix).

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

mod common;
use common::{lieba, scratch};

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../data")
        .join(name)
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A copy of a bundled file or model directory in `dir`.
fn copy(from: &Path, dir: &Path) -> PathBuf {
    let to = dir.join(from.file_name().unwrap());
    if from.is_dir() {
        std::fs::create_dir_all(&to).unwrap();
        for e in std::fs::read_dir(from).unwrap() {
            let e = e.unwrap();
            if e.path().is_file() {
                std::fs::copy(e.path(), to.join(e.file_name())).unwrap();
            }
        }
    } else {
        std::fs::copy(from, &to).unwrap();
    }
    to
}

/// Every file of `dir` with its bytes.
fn snapshot(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut v: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap())
        .filter(|e| e.path().is_file())
        .map(|e| {
            (
                e.file_name().to_string_lossy().into_owned(),
                std::fs::read(e.path()).unwrap(),
            )
        })
        .collect();
    v.sort();
    v
}

#[test]
fn no_output_flag_replaces_an_input_through_links_and_dot_dot() {
    let d = scratch("over-inputs");
    let bal = copy(&data("bal/dubrovnik-1-1-pre.txt"), &d);
    let model = copy(&data("colmap-maupertuis"), &d);
    std::fs::create_dir_all(d.join("sub")).unwrap();
    std::os::unix::fs::symlink(&bal, d.join("link.txt")).unwrap();
    let before_bal = std::fs::read(&bal).unwrap();
    let before_model = snapshot(&model);
    let via_dots = d.join("sub/../dubrovnik-1-1-pre.txt");
    let in_model = model.join("images.txt");
    let model_dots = d.join("sub/../colmap-maupertuis/points3D.txt");
    let link = d.join("link.txt");
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (
            vec![
                "solve",
                bal.to_str().unwrap(),
                "--json",
                bal.to_str().unwrap(),
            ],
            "--json",
        ),
        (
            vec![
                "solve",
                bal.to_str().unwrap(),
                "--json",
                link.to_str().unwrap(),
            ],
            "--json",
        ),
        (
            vec![
                "solve",
                bal.to_str().unwrap(),
                "--report",
                via_dots.to_str().unwrap(),
            ],
            "--report",
        ),
        (
            vec![
                "solve",
                bal.to_str().unwrap(),
                "--covariance",
                bal.to_str().unwrap(),
            ],
            "--covariance",
        ),
        (
            vec![
                "solve",
                model.to_str().unwrap(),
                "--report",
                in_model.to_str().unwrap(),
            ],
            "--report",
        ),
        (
            vec![
                "solve",
                model.to_str().unwrap(),
                "--json",
                model_dots.to_str().unwrap(),
            ],
            "--json",
        ),
    ];
    for (args, flag) in cases {
        let o = lieba(&args);
        let e = stderr(&o);
        assert!(!o.status.success(), "{args:?} succeeded");
        assert!(
            e.contains(flag) && e.contains("is the input"),
            "{args:?}: {e}"
        );
        assert!(
            !e.contains("iteration"),
            "{args:?} solved before refusing: {e}"
        );
    }
    assert_eq!(std::fs::read(&bal).unwrap(), before_bal);
    assert_eq!(snapshot(&model), before_model);
    // Two outputs of one name, and an output that --output writes.
    let same = d.join("same.json");
    let o = lieba(&[
        "solve",
        bal.to_str().unwrap(),
        "--json",
        same.to_str().unwrap(),
        "--report",
        same.to_str().unwrap(),
    ]);
    assert!(
        !o.status.success() && stderr(&o).contains("are the same file"),
        "{}",
        stderr(&o)
    );
    let out = d.join("out");
    let o = lieba(&[
        "solve",
        model.to_str().unwrap(),
        "--output",
        out.to_str().unwrap(),
        "--json",
        out.join("cameras.txt").to_str().unwrap(),
    ]);
    assert!(
        !o.status.success() && stderr(&o).contains("--output"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn outputs_through_a_file_are_refused_before_the_solve() {
    let d = scratch("through-a-file");
    let afile = d.join("afile");
    std::fs::write(&afile, b"x").unwrap();
    let model = data("colmap-maupertuis");
    for args in [
        vec!["--output", "afile/out"],
        vec!["--json", "afile/s.json"],
        vec!["--report", "afile/r.html"],
    ] {
        let mut all = vec!["solve".to_string(), model.to_str().unwrap().to_string()];
        all.extend(args.iter().map(|a| {
            if a.starts_with("afile") {
                d.join(a).to_str().unwrap().to_string()
            } else {
                a.to_string()
            }
        }));
        let o = lieba(&all);
        let e = stderr(&o);
        assert!(!o.status.success(), "{args:?}");
        assert!(
            e.contains("afile is a file, not a directory"),
            "{args:?}: {e}"
        );
        assert!(!e.contains("iteration"), "{args:?}: {e}");
    }
}

#[test]
fn a_report_that_fails_does_not_cost_the_model() {
    // /dev/full passes the check before the solve (it opens for writing)
    // and fails every write, as a full disk does.
    let d = scratch("failed-report");
    let out = d.join("out");
    let json = d.join("s.json");
    let o = lieba(&[
        "solve",
        data("colmap-maupertuis").to_str().unwrap(),
        "--output",
        out.to_str().unwrap(),
        "--report",
        "/dev/full",
        "--json",
        json.to_str().unwrap(),
        "--threads",
        "1",
        "--quiet",
    ]);
    let e = stderr(&o);
    assert!(!o.status.success(), "{e}");
    assert!(e.contains("--report") && e.contains("/dev/full"), "{e}");
    // The model and the JSON are written all the same.
    assert!(out.join("cameras.txt").exists(), "{e}");
    assert!(json.exists(), "{e}");
}

/// `lieba solve` of the bundled Maupertuis model into `out`, one thread.
fn solve_maupertuis_into(out: &Path) -> Vec<String> {
    let model = data("colmap-maupertuis");
    [
        "solve",
        model.to_str().unwrap(),
        "--output",
        out.to_str().unwrap(),
    ]
    .into_iter()
    .chain(["--threads", "1", "--quiet"])
    .map(String::from)
    .collect()
}

/// The model `dir` as pycolmap would see it: the three files' contents.
fn model_of(dir: &Path) -> Option<[Vec<u8>; 3]> {
    let f = |n: &str| std::fs::read(dir.join(n)).ok();
    Some([f("cameras.txt")?, f("images.txt")?, f("points3D.txt")?])
}

#[test]
fn a_writer_killed_at_any_instant_leaves_the_old_model_or_the_new() {
    let d = scratch("killed-writer");
    // The old model in OUT: the bundled one as it is.
    let out = d.join("out");
    std::fs::create_dir_all(&out).unwrap();
    for f in ["cameras.txt", "images.txt", "points3D.txt"] {
        std::fs::copy(data("colmap-maupertuis").join(f), out.join(f)).unwrap();
    }
    std::fs::write(out.join("notes.md"), b"mine").unwrap();
    let old = model_of(&out).unwrap();
    // The new model: what one complete write gives.
    let reference = d.join("reference");
    let started = std::time::Instant::now();
    let o = lieba(&solve_maupertuis_into(&reference));
    assert!(o.status.success(), "{}", stderr(&o));
    let whole = started.elapsed();
    let new = model_of(&reference).unwrap();
    assert_ne!(old, new);
    let (mut saw_old, mut saw_new) = (0, 0);
    // Kill a writer at many instants, from 0.1 to 3 times a whole run
    // (during the solve, during the write, after it: the latest leave room
    // for a loaded machine), then look: the old model or the new, and
    // nothing else.
    for k in 0..40u32 {
        let mut child = Command::new(env!("CARGO_BIN_EXE_lieba"))
            .args(solve_maupertuis_into(&out))
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        std::thread::sleep(whole.mul_f64(0.1 + 2.9 * f64::from(k) / 39.0));
        let _ = child.kill();
        let _ = child.wait();
        let now = model_of(&out).expect("the model directory lost a file");
        if now == old {
            saw_old += 1;
        } else if now == new {
            saw_new += 1;
        } else {
            panic!("instant {k}: a mix of the old and the new model");
        }
        // The user's own file stays.
        assert_eq!(std::fs::read(out.join("notes.md")).unwrap(), b"mine");
        if now == new {
            // Back to the old model for the next instant.
            for (f, bytes) in ["cameras.txt", "images.txt", "points3D.txt"]
                .iter()
                .zip(&old)
            {
                std::fs::write(out.join(f), bytes).unwrap();
            }
        }
    }
    // The next complete write removes what the killed ones left.
    let o = lieba(&solve_maupertuis_into(&out));
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(model_of(&out).unwrap(), new);
    let left: Vec<_> = std::fs::read_dir(&d)
        .unwrap()
        .chain(std::fs::read_dir(&out).unwrap())
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains(".lieba-new-") || n.contains(".lieba-old-") || n.contains(".tmp-"))
        .collect();
    assert!(left.is_empty(), "left behind: {left:?}");
    eprintln!("killed writers: {saw_old} left the old model, {saw_new} the new one");
    // The latest instants come after a whole run: some kill found it done.
    assert!(saw_new > 0 && saw_old > 0, "{saw_old} old, {saw_new} new");
}

#[test]
fn a_second_writer_into_the_same_output_is_refused() {
    let d = scratch("second-writer");
    let out = d.join("out");
    // Hold the lock as a writer would.
    let lock_path = d.join(".out.lieba-lock");
    let f = std::fs::File::create(&lock_path).unwrap();
    use std::os::unix::io::AsRawFd;
    // SAFETY: flock on a file this test owns.
    assert_eq!(
        unsafe { libc::flock(f.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) },
        0
    );
    let o = lieba(&solve_maupertuis_into(&out));
    let e = stderr(&o);
    assert!(!o.status.success(), "{e}");
    assert!(e.contains("another process is writing this output"), "{e}");
    drop(f);
}

/// The bundled Maupertuis model in `dir` with line `line` (1-based) of
/// `file` replaced by `with`.
fn edited_model(dir: &Path, file: &str, line: usize, with: &str) -> PathBuf {
    let model = copy(&data("colmap-maupertuis"), dir);
    let text = std::fs::read_to_string(model.join(file)).unwrap();
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    lines[line - 1] = with.to_string();
    std::fs::write(model.join(file), lines.join("\n") + "\n").unwrap();
    model
}

#[test]
fn inputs_that_are_not_cameras_are_refused_with_file_and_line() {
    let cases = [
        (
            "cameras.txt",
            4,
            "1 SIMPLE_PINHOLE 0 1079 1847.53 959.5 539.5",
            "image size 0 x 1079",
        ),
        (
            "cameras.txt",
            4,
            "1 SIMPLE_PINHOLE 1919 1079 -1847.53 959.5 539.5",
            "focal length -1847.53",
        ),
        (
            "images.txt",
            5,
            "4 5 5 5 5 -7.96417 -4.99505 4.3645 1 03.jpg",
            "has norm 10, not 1",
        ),
    ];
    for (k, (file, line, with, what)) in cases.iter().enumerate() {
        let d = scratch(&format!("not-a-camera-{k}"));
        let model = edited_model(&d, file, *line, with);
        let o = lieba(&["solve", model.to_str().unwrap(), "--quiet"]);
        let e = stderr(&o);
        assert!(!o.status.success(), "{file}: {e}");
        assert!(e.contains(what), "{file}: {e}");
        assert!(
            e.contains(file) && e.contains(&format!("line {line}")),
            "{file}: {e}"
        );
    }
}
