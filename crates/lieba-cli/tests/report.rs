//! `lieba solve --report`: the HTML report is self-contained and renders
//! every figure in headless Chromium without a script error.
//!
//! Chromium is required (`scripts/test` installs Debian's `chromium` when it
//! is missing); without it these tests fail, since a report whose figures
//! were not rendered has not been tested.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
mod common;
use common::scratch;

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../data")
        .join(name)
}

fn solve_with_report(dir: &Path, extra: &[&str]) -> (PathBuf, serde_json::Value) {
    let report = dir.join("report.html");
    let json = dir.join("summary.json");
    let mut args = vec![
        "solve".to_string(),
        "--quiet".into(),
        "--threads".into(),
        "2".into(),
        "--report".into(),
        report.to_str().unwrap().into(),
        "--json".into(),
        json.to_str().unwrap().into(),
    ];
    args.extend(extra.iter().map(|s| s.to_string()));
    let o = Command::new(env!("CARGO_BIN_EXE_lieba"))
        .args(&args)
        .output()
        .unwrap();
    assert!(
        common::finished(&o),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let summary = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    (report, summary)
}

fn chromium() -> Option<PathBuf> {
    for name in ["chromium", "chromium-browser", "google-chrome"] {
        if let Ok(path) = std::env::var("PATH") {
            for dir in std::env::split_paths(&path) {
                let p = dir.join(name);
                if p.is_file() {
                    return Some(p);
                }
            }
        }
    }
    None
}

/// The DOM after the page's scripts ran, from headless Chromium.
fn rendered_dom(report: &Path) -> Option<String> {
    let browser = match chromium() {
        Some(b) => b,
        // Not rendering would leave the figures untested: a failure, never
        // a pass.
        None => panic!(
            "chromium not found: install it (apt-get install chromium; scripts/test \
             does when it can)"
        ),
    };
    let profile = report.parent().unwrap().join("chromium-profile");
    // The DOM goes to a file: a pipe would fill and stall the browser.
    let dom_path = report.with_extension("dom.html");
    let dom_file = std::fs::File::create(&dom_path).unwrap();
    let mut child = Command::new(browser)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--enable-unsafe-swiftshader",
            "--no-first-run",
            // Nothing may be fetched: the report must open offline.
            "--host-resolver-rules=MAP * ~NOTFOUND",
            "--virtual-time-budget=15000",
            &format!("--user-data-dir={}", profile.display()),
            "--dump-dom",
        ])
        .arg(format!("file://{}", report.display()))
        .stdout(dom_file)
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let start = Instant::now();
    loop {
        if child.try_wait().unwrap().is_some() {
            break;
        }
        if start.elapsed() > Duration::from_secs(180) {
            let _ = child.kill();
            panic!("chromium did not finish rendering in 180 s");
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    Some(String::from_utf8_lossy(&std::fs::read(&dom_path).unwrap()).into_owned())
}

/// The opening tag of the element with `id`.
fn tag_of<'a>(dom: &'a str, id: &str) -> &'a str {
    let at = dom
        .find(&format!("id=\"{id}\""))
        .unwrap_or_else(|| panic!("no element {id}"));
    let start = dom[..at].rfind('<').unwrap();
    let end = at + dom[at..].find('>').unwrap();
    &dom[start..=end]
}

fn check_report(report: &Path, summary: &serde_json::Value) {
    check_report_with(report, summary, &[]);
}

/// As check_report, with more figures than the standard ones.
fn check_report_with(report: &Path, summary: &serde_json::Value, extra: &[&str]) {
    let ids: Vec<&str> = lieba::report::FIGURE_IDS
        .iter()
        .copied()
        .chain(extra.iter().copied())
        .collect();
    let html = std::fs::read_to_string(report).unwrap();
    // Self-contained: no external script, style sheet, image or frame.
    for bad in ["<script src", "<link", "<img", "<iframe"] {
        assert!(!html.contains(bad), "report references {bad}");
    }
    for id in &ids {
        assert!(html.contains(&format!("<div id=\"{id}\"")), "no {id}");
    }
    // The summary table carries the JSON's figures.
    let cost = summary["final_cost_px2"].as_f64().unwrap();
    let cell = "<td>final_cost_px2</td><td class=\"num\">";
    let shown = &html[html.find(cell).expect("no final_cost_px2 row") + cell.len()..];
    let shown: f64 = shown[..shown.find('<').unwrap()].parse().unwrap();
    // (serde_json parses floats to within an ulp, not exactly.)
    assert!(
        (shown - cost).abs() <= 1e-15 * cost.abs(),
        "{shown} vs {cost}"
    );
    let n_obs = summary["num_observations"].as_u64().unwrap() as usize;
    let worst = html.split("<table id=\"worst\">").nth(1).unwrap();
    let worst = &worst[..worst.find("</table>").unwrap()];
    assert_eq!(worst.matches("<tr>").count() - 1, n_obs.min(25));

    let Some(dom) = rendered_dom(report) else {
        return;
    };
    let body = tag_of(&dom, "errors");
    assert!(body.starts_with("<pre"));
    let errors = &dom[dom.find("<pre id=\"errors\">").unwrap() + 17..];
    let errors = &errors[..errors.find("</pre>").unwrap()];
    assert!(errors.trim().is_empty(), "the page logged errors: {errors}");
    let b = &dom[dom.find("<body").unwrap()..];
    let body_tag = &b[..b.find('>').unwrap()];
    assert!(
        body_tag.contains(&format!("data-rendered=\"{}\"", ids.len())),
        "not every figure rendered: {body_tag}"
    );
    assert!(body_tag.contains("data-errors=\"0\""), "{body_tag}");
    for id in &ids {
        let tag = tag_of(&dom, id);
        assert!(tag.contains("js-plotly-plot"), "{id} was not drawn: {tag}");
    }
    // The 3-D view is WebGL: it must have made its canvas.
    let scene = &dom[dom.find("id=\"fig-scene\"").unwrap()..];
    let scene = &scene[..scene.find("id=\"fig-residuals\"").unwrap()];
    assert!(scene.contains("<canvas"), "the 3-D view has no canvas");
}

#[test]
fn dinosaur_report_renders_every_figure() {
    let dir = scratch("dino");
    let (report, summary) = solve_with_report(&dir, &["--max-iterations", "15"]);
    check_report(&report, &summary);
}

/// With --covariance the report draws the uncertainty ellipsoids and lists
/// the least determined directions (the dinosaur's: focal lengths).
#[test]
fn a_report_with_the_covariance_shows_the_uncertainty() {
    let dir = scratch("dino-cov");
    let cov = dir.join("cov.json");
    let (report, summary) = solve_with_report(
        &dir,
        &[
            "--max-iterations",
            "15",
            "--covariance",
            cov.to_str().unwrap(),
            "--covariance-gauge",
            "lieba",
        ],
    );
    check_report_with(&report, &summary, &["fig-uncertainty"]);
    let html = std::fs::read_to_string(&report).unwrap();
    assert!(html.contains("3σ ellipsoids of every camera centre"));
    let table = &html[html
        .find("Least determined directions</h3>")
        .expect("no directions")..];
    let table = &table[..table.find("</table>").unwrap()];
    assert_eq!(table.matches("<tr>").count(), 1 + 5, "{table}");
    assert!(
        table.contains(" f "),
        "the focal lengths are the least determined: {table}"
    );
}

#[test]
fn bal_report_renders_every_figure() {
    let dir = scratch("bal");
    let file = data("bal/dubrovnik-3-7-pre.txt");
    let (report, summary) = solve_with_report(&dir, &[file.to_str().unwrap()]);
    check_report(&report, &summary);
}

#[test]
fn an_unwritable_report_is_refused_before_solving() {
    let o = Command::new(env!("CARGO_BIN_EXE_lieba"))
        .args(["solve", "--report", "/nonexistent-lieba-dir/r.html"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("/nonexistent-lieba-dir/r.html") && err.contains("does not exist"),
        "{err}"
    );
    // Refused before the solve: no iteration table was printed.
    assert!(!String::from_utf8_lossy(&o.stdout).contains("iter"));
}
