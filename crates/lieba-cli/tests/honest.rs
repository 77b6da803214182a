//! Honest stops: hostile but legal inputs end with the doubt that tripped,
//! in the summary, the JSON's `warnings` and exit status 3, never as a
//! plain success; and inputs that are not cameras, or whose points cannot
//! be adjusted, are named as the file names them.

mod common;
use common::{lieba, scratch};
use std::path::{Path, PathBuf};
use std::process::Output;

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// A BAL file as its numbers: (header, observations as (camera, point,
/// x, y), cameras' 9 numbers, points' 3).
struct Bal {
    observations: Vec<(usize, usize, f64, f64)>,
    cameras: Vec<[f64; 9]>,
    points: Vec<[f64; 3]>,
}

impl Bal {
    fn read(path: &Path) -> Bal {
        let text = std::fs::read_to_string(path).unwrap();
        let t: Vec<&str> = text.split_whitespace().collect();
        let n = |i: usize| t[i].parse::<usize>().unwrap();
        let f = |i: usize| t[i].parse::<f64>().unwrap();
        let (nc, np, no) = (n(0), n(1), n(2));
        let observations = (0..no)
            .map(|k| {
                let b = 3 + 4 * k;
                (n(b), n(b + 1), f(b + 2), f(b + 3))
            })
            .collect();
        let c0 = 3 + 4 * no;
        let cameras = (0..nc)
            .map(|c| std::array::from_fn(|j| f(c0 + 9 * c + j)))
            .collect();
        let p0 = c0 + 9 * nc;
        let points = (0..np)
            .map(|p| std::array::from_fn(|j| f(p0 + 3 * p + j)))
            .collect();
        Bal {
            observations,
            cameras,
            points,
        }
    }

    /// Writes it, one observation per line and one parameter per line as
    /// the official files do: camera c's numbers start at line
    /// 2 + no + 9c, point p's at 2 + no + 9nc + 3p.
    fn write(&self, path: &Path) {
        let mut s = format!(
            "{} {} {}\n",
            self.cameras.len(),
            self.points.len(),
            self.observations.len()
        );
        for (c, p, x, y) in &self.observations {
            s += &format!("{c} {p} {x:e} {y:e}\n");
        }
        for c in &self.cameras {
            c.iter().for_each(|v| s += &format!("{v:e}\n"));
        }
        for p in &self.points {
            p.iter().for_each(|v| s += &format!("{v:e}\n"));
        }
        std::fs::write(path, s).unwrap();
    }
}

/// A small synthetic BAL problem (8 cameras, 300 points seen 3 times,
/// 0.5 px noise), read back.
fn synthetic(dir: &Path) -> Bal {
    let path = dir.join("synthetic.bal");
    let o = lieba(&[
        "synthetic",
        "--cameras",
        "8",
        "--points",
        "300",
        "--views",
        "3",
        "--noise",
        "0.5",
        path.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    Bal::read(&path)
}

/// `lieba solve FILE --quiet --json J` (and `extra`): the output and the
/// JSON summary.
fn solve(file: &Path, extra: &[&str]) -> (Output, serde_json::Value) {
    let json = file.with_extension("json");
    let _ = std::fs::remove_file(&json);
    let mut args = vec![
        "solve",
        file.to_str().unwrap(),
        "--quiet",
        "--threads",
        "2",
        "--json",
        json.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let o = lieba(&args);
    let v = match std::fs::read_to_string(&json) {
        Ok(t) => serde_json::from_str(&t).unwrap(),
        Err(_) => serde_json::Value::Null,
    };
    (o, v)
}

fn warnings(v: &serde_json::Value) -> Vec<String> {
    v["warnings"]
        .as_array()
        .unwrap_or_else(|| panic!("no warnings list in {v}"))
        .iter()
        .map(|w| w.as_str().unwrap().to_string())
        .collect()
}

/// A doubtful run: exit status 3, the outputs written, the doubt in the
/// printed summary, on stderr and in the JSON's warnings.
fn assert_doubt(o: &Output, v: &serde_json::Value, fragment: &str) {
    assert_eq!(o.status.code(), Some(3), "{}\n{}", stdout(o), stderr(o));
    let w = warnings(v);
    assert!(w.iter().any(|w| w.contains(fragment)), "{fragment}: {w:?}");
    let out = stdout(o);
    let doubts = &out[out
        .find("doubts")
        .unwrap_or_else(|| panic!("no doubts in {out}"))..];
    assert!(doubts.contains(fragment), "{out}");
    assert!(
        stderr(o).contains("the result is doubtful"),
        "{}",
        stderr(o)
    );
}

#[test]
fn a_clean_solve_has_an_empty_warnings_list_and_exits_0() {
    let d = scratch("clean");
    let file = d.join("p.bal");
    synthetic(&d).write(&file);
    let (o, v) = solve(&file, &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(warnings(&v), Vec::<String>::new());
    assert!(!stdout(&o).contains("doubts"), "{}", stdout(&o));
}

#[test]
fn focal_lengths_of_a_micro_pixel_say_the_fit_is_far_beyond_noise() {
    let d = scratch("tiny-focal");
    let mut bal = synthetic(&d);
    bal.cameras.iter_mut().for_each(|c| c[6] = 1e-12);
    let file = d.join("p.bal");
    bal.write(&file);
    let (o, v) = solve(&file, &[]);
    assert_doubt(&o, &v, "far beyond pixel");
    assert_ne!(v["termination"]["reason"], "converged");
}

#[test]
fn observations_all_at_the_origin_collapse_the_focal_lengths() {
    let d = scratch("origin");
    let mut bal = synthetic(&d);
    bal.observations
        .iter_mut()
        .for_each(|o| (o.2, o.3) = (0.0, 0.0));
    let file = d.join("p.bal");
    bal.write(&file);
    let (o, v) = solve(&file, &[]);
    assert_doubt(&o, &v, "collapsed");
}

#[test]
fn observations_in_micro_pixels_end_far_beyond_noise() {
    let d = scratch("scaled");
    let mut bal = synthetic(&d);
    bal.observations
        .iter_mut()
        .for_each(|o| (o.2, o.3) = (o.2 * 1e6, o.3 * 1e6));
    let file = d.join("p.bal");
    bal.write(&file);
    let (o, v) = solve(&file, &["--max-iterations", "200"]);
    assert_doubt(&o, &v, "far beyond pixel");
}

#[test]
fn a_stop_at_max_iterations_is_not_a_success() {
    let d = scratch("max-iterations");
    let file = d.join("p.bal");
    synthetic(&d).write(&file);
    let (o, v) = solve(&file, &["--max-iterations", "1"]);
    assert_eq!(v["termination"]["reason"], "max_iterations");
    assert_doubt(&o, &v, "stopped at max_iterations");
}

#[test]
fn without_redundancy_e_is_said_to_be_undefined_not_nan() {
    let d = scratch("dof");
    // 2 cameras and 3 points seen by both: 12 residuals, 20 unknowns.
    let mut bal = synthetic(&d);
    bal.observations.retain(|o| o.0 < 2);
    let mut seen = std::collections::BTreeMap::<usize, usize>::new();
    bal.observations
        .iter()
        .for_each(|o| *seen.entry(o.1).or_default() += 1);
    let both: Vec<usize> = seen
        .iter()
        .filter(|(_, &n)| n == 2)
        .map(|(&p, _)| p)
        .take(3)
        .collect();
    assert_eq!(both.len(), 3);
    bal.observations.retain(|o| both.contains(&o.1));
    bal.observations
        .iter_mut()
        .for_each(|o| o.1 = both.iter().position(|&p| p == o.1).unwrap());
    bal.points = both.iter().map(|&p| bal.points[p]).collect();
    bal.cameras.truncate(2);
    let file = d.join("p.bal");
    bal.write(&file);
    let (o, v) = solve(&file, &[]);
    let out = stdout(&o);
    assert!(v["dof"].as_i64().unwrap() <= 0, "{v}");
    assert!(v["final_e_px"].is_null(), "{v}");
    assert!(out.contains("undefined: dof"), "{out}");
    assert!(!out.contains("NaN") && !stderr(&o).contains("NaN"), "{out}");
}

#[test]
fn a_bal_focal_length_that_is_not_positive_is_refused_with_its_line() {
    let d = scratch("negative-focal");
    let mut bal = synthetic(&d);
    bal.cameras[3][6] = -500.0;
    let file = d.join("p.bal");
    bal.write(&file);
    let (o, _) = solve(&file, &[]);
    assert_eq!(o.status.code(), Some(1));
    let line = 2 + bal.observations.len() + 9 * 3 + 6;
    let want = format!("{}: line {line}: camera 3 f = ", file.display());
    assert!(stderr(&o).contains(&want), "{want}\n{}", stderr(&o));
    assert!(stderr(&o).contains("must be positive"), "{}", stderr(&o));
}

/// A point seen by one camera only is dropped with a warning, as from a
/// COLMAP model, and the rest is solved; an error about a point then names
/// it as the file does (its index and line), not by lieba's renumbering.
#[test]
fn single_views_are_dropped_and_errors_name_the_files_point() {
    let d = scratch("single");
    let mut bal = synthetic(&d);
    // Point 5 keeps only its first observation.
    let first = bal.observations.iter().position(|o| o.1 == 5).unwrap();
    let mut k = 0;
    bal.observations.retain(|o| {
        k += 1;
        o.1 != 5 || k - 1 == first
    });
    let file = d.join("p.bal");
    bal.write(&file);
    let (o, v) = solve(&file, &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("seen from one camera only") && stderr(&o).contains("point 5"),
        "{}",
        stderr(&o)
    );
    assert_eq!(v["num_points"], 299);
    // Point 200 of the file is problem point 199 after the drop; a
    // keypoint of it at 1e300 is named as point 200, with its line.
    let bad = bal.observations.iter().position(|o| o.1 == 200).unwrap();
    bal.observations[bad].2 = 1e300;
    bal.write(&file);
    let (o, _) = solve(&file, &[]);
    assert_eq!(o.status.code(), Some(1));
    let line = 2 + bal.observations.len() + 9 * bal.cameras.len() + 3 * 200;
    let want = format!("point 200 of {} (line {line})", file.display());
    assert!(stderr(&o).contains(&want), "{want}\n{}", stderr(&o));
    assert!(!stderr(&o).contains("point 199"), "{}", stderr(&o));
}

/// `experiment two-view` prints numbers, never Rust's `Some(…)`; a
/// `two-view` whose matches fall outside the image size says so.
#[test]
fn two_view_output_is_numbers_and_says_when_the_image_size_is_wrong() {
    let o = lieba(&["experiment", "two-view", "--trials", "2"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(!stdout(&o).contains("Some("), "{}", stdout(&o));
    let d = scratch("two-view");
    let matches = two_view_matches(&d, 1500.0);
    let o = lieba(&["two-view", matches.to_str().unwrap(), "--quiet"]);
    assert!(
        stderr(&o).contains("lie outside the image size 600 × 600 px"),
        "{}",
        stderr(&o)
    );
    let o = lieba(&[
        "two-view",
        matches.to_str().unwrap(),
        "--quiet",
        "--image-size",
        "3000",
        "3000",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        !stderr(&o).contains("outside the image size"),
        "{}",
        stderr(&o)
    );
}

/// Exact projections of random points into two cameras of focal length
/// 2000 px looking at them, principal point (scale, scale).
fn two_view_matches(dir: &Path, centre: f64) -> PathBuf {
    let path = dir.join("matches.txt");
    let mut s = String::new();
    let mut seed = 12345u64;
    let mut rand = || {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    };
    let f = 2000.0;
    for _ in 0..60 {
        let x = [rand() * 2.0, rand() * 2.0, 6.0 + rand() * 2.0];
        // Camera 2: moved 1 along x, turned 0.1 rad about y.
        let (c, sn) = (0.1f64.cos(), 0.1f64.sin());
        let d = [x[0] - 1.0, x[1], x[2]];
        let x2 = [c * d[0] - sn * d[2], d[1], sn * d[0] + c * d[2]];
        s += &format!(
            "{} {} {} {}\n",
            f * x[0] / x[2] + centre,
            f * x[1] / x[2] + centre,
            f * x2[0] / x2[2] + centre,
            f * x2[1] / x2[2] + centre
        );
    }
    std::fs::write(&path, s).unwrap();
    path
}

/// `--max-iterations 0` asks for the evaluation alone (the cost or the
/// covariance at the given values): a success, nothing doubted.
#[test]
fn an_evaluation_alone_is_not_doubted() {
    let d = scratch("evaluate");
    let file = d.join("p.bal");
    synthetic(&d).write(&file);
    let (o, v) = solve(&file, &["--max-iterations", "0"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(v["iterations"], 0);
    assert_eq!(warnings(&v), Vec::<String>::new());
}

/// A Bundler camera's negative focal length is refused at its own line
/// (0 marks an unregistered camera and is read as such).
#[test]
fn a_bundler_focal_length_below_zero_is_refused_at_its_line() {
    let d = scratch("bundler-focal");
    let text = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/bundler-kermit/bundle.out"),
    )
    .unwrap();
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    // Line 3 is camera 0's "f k1 k2" (after the header and the counts).
    let rest: Vec<String> = lines[2]
        .split_whitespace()
        .skip(1)
        .map(str::to_string)
        .collect();
    lines[2] = format!(
        "-{} {}",
        lines[2].split_whitespace().next().unwrap(),
        rest.join(" ")
    );
    let file = d.join("bundle.out");
    std::fs::write(&file, lines.join("\n") + "\n").unwrap();
    let (o, _) = solve(&file, &[]);
    assert_eq!(o.status.code(), Some(1));
    let want = format!("{}: line 3: camera 0 f = -", file.display());
    assert!(stderr(&o).contains(&want), "{want}\n{}", stderr(&o));
}
