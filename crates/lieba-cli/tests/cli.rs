//! The `lieba` binary end to end: good runs write what they promise, bad
//! input gets a message naming the file and line and a non-zero exit.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
mod common;
use common::{lieba, scratch};

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../data")
        .join(name)
}

/// The first `rows` tracks of the dinosaur, with `edit` applied to the lines.
fn tracks(dir: &Path, rows: usize, edit: impl Fn(usize, String) -> String) -> PathBuf {
    let text = std::fs::read_to_string(data("viff.xy")).unwrap();
    let out: Vec<String> = text
        .lines()
        .take(rows)
        .enumerate()
        .map(|(i, l)| edit(i, l.to_string()))
        .collect();
    let p = dir.join("tracks.xy");
    std::fs::write(&p, out.join("\n") + "\n").unwrap();
    p
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn solve_small(t: &Path, p: &Path, extra: &[&str]) -> Output {
    let mut args = vec![
        "solve",
        "--tracks",
        t.to_str().unwrap(),
        "--projections",
        p.to_str().unwrap(),
        "--max-iterations",
        "3",
        "--quiet",
    ];
    args.extend_from_slice(extra);
    lieba(&args)
}

#[test]
fn bundled_dinosaur_writes_json_and_output() {
    let dir = scratch("good");
    let json = dir.join("summary.json");
    let out = dir.join("out");
    let o = lieba(&[
        "solve",
        "--strategy",
        "paper",
        "--gauge-axis",
        "y",
        "--max-iterations",
        "5",
        "--threads",
        "2",
        "--json",
        json.to_str().unwrap(),
        "--output",
        out.to_str().unwrap(),
    ]);
    assert!(common::finished(&o), "{}", stderr(&o));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("iter") && stdout.contains("lieba summary"));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    for key in [
        "initial_e_px",
        "final_e_px",
        "iterations",
        "initial_cost",
        "final_cost",
        "termination",
        "strategy",
        "threads",
        "seconds",
        "num_cameras",
        "num_points",
        "num_observations",
        "num_unknowns",
        "initial_cost_px2",
        "final_cost_px2",
        "history",
    ] {
        assert!(v.get(key).is_some(), "JSON lacks {key}");
    }
    for key in ["total", "evaluate", "schur", "solve", "update"] {
        assert!(v["seconds"].get(key).is_some(), "seconds lacks {key}");
    }
    for key in ["reason", "value", "threshold"] {
        assert!(v["termination"].get(key).is_some());
    }
    let h = &v["history"][1];
    for key in [
        "iteration",
        "e_px",
        "cost",
        "cost_px2",
        "damping",
        "accepted",
        "seconds",
    ] {
        assert!(h.get(key).is_some(), "history entry lacks {key}");
    }
    assert_eq!(v["num_unknowns"], 15266);
    assert_eq!(v["iterations"], 5);
    // 5 of the paper run's 149 iterations: the stop is doubted, exit 3.
    assert_eq!(o.status.code(), Some(3));
    let warnings = v["warnings"].as_array().unwrap();
    assert_eq!(warnings.len(), 1, "{warnings:?}");
    assert!(warnings[0]
        .as_str()
        .unwrap()
        .starts_with("stopped at max_iterations (5 accepted steps)"));
    // 0.5 Σρ² and E agree: E = 2·cost_px2/f0².
    let (e, c) = (
        v["final_cost"].as_f64().unwrap(),
        v["final_cost_px2"].as_f64().unwrap(),
    );
    assert!((e - 2.0 * c / 360000.0).abs() < 1e-12 * e);
    for f in ["cameras.txt", "projections.txt", "points.txt", "points.ply"] {
        assert!(out.join(f).is_file(), "missing {f}");
    }
    let points = std::fs::read_to_string(out.join("points.txt")).unwrap();
    assert_eq!(points.lines().filter(|l| !l.starts_with('#')).count(), 4983);
    assert!(!std::fs::read_dir(&out).unwrap().any(|e| e
        .unwrap()
        .file_name()
        .to_string_lossy()
        .contains(".tmp")));
    // The written projections read back and solve again.
    let o = solve_small(
        &data("viff.xy"),
        &out.join("projections.txt"),
        &["--strategy", "paper"],
    );
    assert!(common::finished(&o), "{}", stderr(&o));
}

#[test]
fn text_and_per_frame_projection_files_read() {
    let dir = scratch("perframe");
    let text = std::fs::read_to_string(data("dino_Ps_108x4.txt")).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    let pdir = dir.join("P");
    std::fs::create_dir_all(&pdir).unwrap();
    for k in 0..36 {
        std::fs::write(
            pdir.join(format!("viff.{k:03}.P")),
            lines[3 * k..3 * k + 3].join("\n") + "\n",
        )
        .unwrap();
    }
    let t = tracks(&dir, 300, |_, l| l);
    let a = solve_small(&t, &pdir, &["--json", dir.join("a.json").to_str().unwrap()]);
    let b = solve_small(
        &t,
        &data("dino_Ps_108x4.txt"),
        &["--json", dir.join("b.json").to_str().unwrap()],
    );
    assert!(
        common::finished(&a) && common::finished(&b),
        "{}{}",
        stderr(&a),
        stderr(&b)
    );
    let ja: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("a.json")).unwrap()).unwrap();
    let jb: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("b.json")).unwrap()).unwrap();
    assert_eq!(ja["final_cost"], jb["final_cost"]);
}

fn assert_fails(o: &Output, needles: &[&str]) {
    assert!(!o.status.success(), "expected failure");
    let e = stderr(o);
    assert!(!e.contains("panicked"), "panic: {e}");
    for n in needles {
        assert!(e.contains(n), "message {e:?} lacks {n:?}");
    }
}

#[test]
fn bad_tracks_files_name_the_line() {
    let dir = scratch("badtracks");
    let ps = data("dino_Ps.mat");
    // Truncated: the last line cut in the middle.
    let t = tracks(
        &dir,
        50,
        |i, l| if i == 49 { l[..40].to_string() } else { l },
    );
    assert_fails(
        &solve_small(&t, &ps, &[]),
        &["tracks.xy", "line 50", "fields"],
    );
    // Non-numeric.
    let t = tracks(&dir, 50, |i, l| {
        if i == 9 {
            l.replacen("-1.00", "abc", 1)
        } else {
            l
        }
    });
    assert_fails(
        &solve_small(&t, &ps, &[]),
        &["tracks.xy", "line 10", "'abc' is not a number"],
    );
    // Wrong column count everywhere: the frames do not match the matrices.
    let t = tracks(&dir, 50, |_, l| {
        l.split_whitespace().take(70).collect::<Vec<_>>().join(" ")
    });
    assert_fails(
        &solve_small(&t, &ps, &[]),
        &["35 frames", "36 projection matrices"],
    );
    // NaN.
    let t = tracks(&dir, 50, |i, l| {
        if i == 4 {
            l.replacen("-1.00", "NaN", 2)
        } else {
            l
        }
    });
    assert_fails(
        &solve_small(&t, &ps, &[]),
        &["line 5", "not a finite number"],
    );
    // Half-missing pair.
    let t = tracks(&dir, 50, |i, l| {
        if i == 2 {
            l.replacen("-1.00", "5.00", 1)
        } else {
            l
        }
    });
    assert_fails(&solve_small(&t, &ps, &[]), &["line 3", "half missing"]);
    // Empty.
    let t = tracks(&dir, 0, |_, l| l);
    assert_fails(&solve_small(&t, &ps, &[]), &["no tracks"]);
    // Missing file.
    assert_fails(&solve_small(&dir.join("nope.xy"), &ps, &[]), &["nope.xy"]);
}

#[test]
fn bad_projections_name_the_frame_or_line() {
    let dir = scratch("badps");
    let t = tracks(&dir, 100, |_, l| l);
    let text = std::fs::read_to_string(data("dino_Ps_108x4.txt")).unwrap();
    let lines: Vec<String> = text.lines().map(String::from).collect();
    let write = |name: &str, ls: &[String]| {
        let p = dir.join(name);
        std::fs::write(&p, ls.join("\n") + "\n").unwrap();
        p
    };
    // Singular: frame 5's left 3×3 part has a zero row.
    let mut sing = lines.clone();
    sing[3 * 4 + 2] = "0 0 0 1".into();
    assert_fails(
        &solve_small(&t, &write("sing.txt", &sing), &[]),
        &["frame 5", "singular"],
    );
    // Missing frame: 35 matrices for 36 frames.
    assert_fails(
        &solve_small(&t, &write("short.txt", &lines[..105]), &[]),
        &["36 frames", "35 projection matrices"],
    );
    // Ends inside a matrix.
    assert_fails(
        &solve_small(&t, &write("cut.txt", &lines[..107]), &[]),
        &["cut.txt", "line 107", "ends inside matrix 36"],
    );
    // A row with 3 numbers.
    let mut three = lines.clone();
    three[7] = "1 2 3".into();
    assert_fails(
        &solve_small(&t, &write("three.txt", &three), &[]),
        &["three.txt", "line 8", "3 numbers"],
    );
    // A truncated MAT file.
    let mat = std::fs::read(data("dino_Ps.mat")).unwrap();
    let p = dir.join("cut.mat");
    std::fs::write(&p, &mat[..2000]).unwrap();
    assert_fails(&solve_small(&t, &p, &[]), &["cut.mat", "byte"]);
}

#[test]
fn single_view_tracks_are_skipped_and_counted() {
    let dir = scratch("skip");
    // Row 0 keeps only its first observation.
    let t = tracks(&dir, 100, |i, l| {
        let mut f: Vec<String> = l.split_whitespace().map(String::from).collect();
        if i == 0 {
            f[2] = "-1.00".into();
            f[3] = "-1.00".into();
        }
        f.join(" ")
    });
    let json = dir.join("s.json");
    let o = solve_small(
        &t,
        &data("dino_Ps.mat"),
        &["--json", json.to_str().unwrap()],
    );
    assert!(common::finished(&o), "{}", stderr(&o));
    assert!(stderr(&o).contains("skipped 1 tracks seen in fewer than two frames"));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["initialisation"]["skipped_single_view_tracks"], 1);
    assert_eq!(v["num_points"], 99);
}

#[test]
fn bad_options_are_refused() {
    assert_fails(&lieba(&["solve", "--epsilon=-1"]), &["epsilon"]);
    assert_fails(&lieba(&["solve", "--strategy", "fast"]), &["fast"]);
    assert_fails(&lieba(&["solve", "--fix", "k9"]), &["--fix k9"]);
}

fn write_matches(dir: &Path, rows: &[[f64; 4]], name: &str) -> PathBuf {
    let text: String = rows
        .iter()
        .map(|m| format!("{} {} {} {}\n", m[0], m[1], m[2], m[3]))
        .collect();
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn two_view_command_solves_and_reports() {
    let dir = scratch("twoview");
    let m = write_matches(
        &dir,
        &lieba::paper::experiment::simulate(0.1, 3),
        "matches.txt",
    );
    let json = dir.join("tv.json");
    let out = dir.join("out");
    let o = lieba(&[
        "two-view",
        m.to_str().unwrap(),
        "--json",
        json.to_str().unwrap(),
        "--output",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["num_points"], 91);
    assert_eq!(v["num_unknowns"], 3 * 91 + 7);
    assert_eq!(v["dof"], 91 - 7);
    let e_ba = v["final_e_px"].as_f64().unwrap();
    let e_f = v["two_view"]["optimal_f_e_px"].as_f64().unwrap();
    assert!((e_ba - e_f).abs() < 1e-6 * e_f);
    assert!(out.join("points.ply").is_file());

    let o = lieba(&[
        "experiment",
        "two-view",
        "--trials",
        "3",
        "--json",
        dir.join("exp.json").to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(String::from_utf8_lossy(&o.stdout).contains("mean e^2/sigma^2"));
}

#[test]
fn two_view_bad_input_is_refused() {
    let dir = scratch("twoviewbad");
    let m = lieba::paper::experiment::simulate(0.1, 3);
    let few = write_matches(&dir, &m[..7], "few.txt");
    assert_fails(&lieba(&["two-view", few.to_str().unwrap()]), &["7"]);
    let p = dir.join("bad.txt");
    std::fs::write(&p, "1 2 3 4\n1 2 3\n").unwrap();
    assert_fails(
        &lieba(&["two-view", p.to_str().unwrap()]),
        &["bad.txt", "line 2", "x y x' y'"],
    );
    std::fs::write(&p, "1 2 3 4\n1 2 inf 4\n").unwrap();
    assert_fails(
        &lieba(&["two-view", p.to_str().unwrap()]),
        &["line 2", "finite"],
    );
    assert_fails(
        &lieba(&["experiment", "two-view", "--sigma=-1"]),
        &["sigma"],
    );
}

#[test]
fn ctrl_c_stops_cleanly_and_writes_the_best_state() {
    let dir = scratch("ctrlc");
    let (json, out) = (dir.join("s.json"), dir.join("out"));
    let child = Command::new(env!("CARGO_BIN_EXE_lieba"))
        .args([
            "solve",
            "--strategy",
            "paper",
            "--gauge-axis",
            "y",
            "--epsilon",
            "0",
            "--threads",
            "1",
            "--quiet",
        ])
        .args([
            "--json",
            json.to_str().unwrap(),
            "--output",
            out.to_str().unwrap(),
        ])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(700));
    let kill = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(kill.success());
    let o = child.wait_with_output().unwrap();
    assert_eq!(o.status.code(), Some(130), "{}", stderr(&o));
    assert!(stderr(&o).contains("interrupted"));
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["termination"]["reason"], "interrupted");
    assert!(v["final_cost"].as_f64().unwrap() < v["initial_cost"].as_f64().unwrap());
    assert!(out.join("points.ply").is_file());
}

#[test]
fn threads_beyond_the_cores_are_capped_with_a_warning() {
    let cores = std::thread::available_parallelism().unwrap().get();
    let dir = scratch("threads");
    let json = dir.join("s.json");
    let asked = (cores + 7).to_string();
    let o = lieba(&[
        "solve",
        "--threads",
        &asked,
        "--max-iterations",
        "1",
        "--quiet",
        "--json",
        json.to_str().unwrap(),
    ]);
    assert!(
        common::finished(&o),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains(&format!(
            "threads {asked}: this machine has {cores} cores; using {cores}"
        )) && err.contains("--threads-exact"),
        "{err}"
    );
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(s["threads"], cores);
    // --threads-exact insists.
    let o = lieba(&[
        "solve",
        "--threads",
        &asked,
        "--threads-exact",
        "--max-iterations",
        "1",
        "--quiet",
        "--json",
        json.to_str().unwrap(),
    ]);
    assert!(common::finished(&o));
    assert!(!String::from_utf8_lossy(&o.stderr).contains("this machine has"));
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(s["threads"].as_u64().unwrap(), cores as u64 + 7);
}

#[test]
fn the_preconditioner_is_recorded_and_an_unused_one_is_reported() {
    let dir = scratch("preconditioner");
    let json = dir.join("s.json");
    let model = data("colmap-maupertuis");
    let run = |solver: &str, input: Option<&Path>| {
        let mut args = vec!["solve"];
        if let Some(p) = input {
            args.push(p.to_str().unwrap());
        }
        args.extend_from_slice(&[
            "--linear-solver",
            solver,
            "--preconditioner",
            "chain",
            "--max-iterations",
            "2",
            "--quiet",
            "--json",
            json.to_str().unwrap(),
        ]);
        let o = lieba(&args);
        assert!(common::finished(&o), "{}", stderr(&o));
        let s: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        (stderr(&o), s)
    };
    let (err, s) = run("iterative", None);
    assert_eq!(s["preconditioner"], "chain");
    assert!(!err.contains("not used"), "{err}");
    // A factorisation has no preconditioner: the option is reported, not
    // silently dropped.
    let (err, s) = run("sparse", None);
    assert!(s["preconditioner"].is_null(), "{s}");
    assert!(
        err.contains("preconditioner chain not used") && err.contains("--linear-solver iterative"),
        "{err}"
    );
    // Cameras that share parameters (one COLMAP camera for every image)
    // keep Schur–Jacobi over their parameter blocks, and say so.
    let (err, s) = run("iterative", Some(&model));
    assert_eq!(s["preconditioner"], "jacobi");
    assert!(
        err.contains("preconditioner chain not used: cameras that share parameters"),
        "{err}"
    );
}

#[test]
fn an_unwritable_output_is_refused_before_the_solve() {
    let dir = scratch("unwritable");
    let file = dir.join("a-file");
    std::fs::write(&file, b"x").unwrap();
    // A --json under a regular file, and an --output that is a file: both
    // refused at once, with nothing written.
    let json = file.join("s.json");
    let started = std::time::Instant::now();
    let o = lieba(&["solve", "--quiet", "--json", json.to_str().unwrap()]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("a-file"));
    let o = lieba(&["solve", "--quiet", "--output", file.to_str().unwrap()]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("not a directory"));
    assert!(
        started.elapsed().as_secs_f64() < 0.5,
        "refused only after working"
    );
    assert!(o.stdout.is_empty(), "nothing printed: no solve ran");
    assert_eq!(std::fs::read(&file).unwrap(), b"x");
}
