//! The `--json` summary is an interface: its fields and values must not
//! change when the code is reorganised. The fixtures in `tests/fixtures/`
//! were written by the binary of commit f51504b (before the solver was split
//! into options, preprocessing, strategies and summary) with one thread, so
//! the runs are deterministic. Every field must be present with the same
//! value; only wall-clock times (`seconds`) differ. Floats are compared to
//! 1e-9 relative, which allows for another CPU's rounding but not for a
//! changed iteration. The only fields allowed to be new are listed in
//! `ADDED`.
//!
//! The runs compared field by field use the baseline kernels
//! (`LIEBA_SIMD=baseline`): the x86-64-v3 twins fuse the elimination's
//! multiply-adds (issue 14, `simd.rs`), which moves the last bits of every
//! product and so, over a long run, the intermediate values by more than
//! 1e-9. Each run is repeated with the machine's own kernels, and there the
//! final cost must agree with the fixture's to 1e-6 relative (or 1e-12 px²
//! where the cost is at rounding level).
//!
//! One fixture was rewritten since, on purpose: `colmap.before.json`
//! (issue 10). The Maupertuis model's one camera is shared by its 4 images;
//! f51504b held its focal length (one BAL camera per image), lieba now
//! refines it once from all four, as COLMAP does: one unknown more, a lower
//! final cost (403.128330 against 403.128350 px²). And again when lieba
//! took COLMAP's residuals: the model's 5 image–point pairs with two
//! keypoints are two residuals each (3355, COLMAP's count, where there were
//! 3350 merged to their means): final cost 403.480434 px², the sum over
//! every keypoint that pycolmap computes.

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The summary of `lieba solve --threads 1 ARGS`, with the baseline
/// kernels or the machine's own.
fn summary(fixture: &str, args: &[&str], baseline: bool) -> Value {
    let out_dir = std::env::temp_dir().join(format!(
        "lieba-json-{}-{fixture}-{baseline}",
        std::process::id()
    ));
    std::fs::create_dir_all(&out_dir).unwrap();
    let json = out_dir.join("summary.json");
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_lieba"));
    cmd.current_dir(root())
        .args(["solve", "--threads", "1", "--quiet", "--json"])
        .arg(&json)
        .args(args)
        .env_remove("LIEBA_SIMD");
    if baseline {
        cmd.env("LIEBA_SIMD", "baseline");
    }
    let status = cmd.output().unwrap();
    assert!(
        status.status.success(),
        "{fixture}: {}",
        String::from_utf8_lossy(&status.stderr)
    );
    let now: Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let _ = std::fs::remove_dir_all(out_dir);
    now
}

fn run(fixture: &str, args: &[&str]) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(format!("{fixture}.before.json"));
    let before: Value = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let now = summary(fixture, args, true);
    let mut differences = Vec::new();
    compare("", &before, &now, &mut differences);
    assert!(
        differences.is_empty(),
        "{fixture}: the JSON summary changed:\n{}",
        differences.join("\n")
    );
    // The machine's own kernels (FMA where it has them): the same minimum.
    let own = summary(fixture, args, false);
    let (a, b) = (
        before["final_cost_px2"].as_f64().unwrap(),
        own["final_cost_px2"].as_f64().unwrap(),
    );
    assert!(
        (a - b).abs() <= 1e-6 * a.abs().max(b.abs()) + 1e-12,
        "{fixture}: final ½Σρ² {b} with this machine's kernels, {a} in the fixture"
    );
}

/// Top-level fields added after the fixtures were recorded (issue 15: the
/// RMS reprojection error users compare with COLMAP and Ceres; issue 14:
/// the iterative solver's preconditioner; the warnings list of honest
/// stops, always present).
const ADDED: &[&str] = &[
    "initial_rms_px",
    "final_rms_px",
    "held",
    "preconditioner",
    "warnings",
];

fn compare(at: &str, a: &Value, b: &Value, out: &mut Vec<String>) {
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => {
            // Fields added since, and only those, may be new.
            let kx: Vec<_> = x.keys().collect();
            let ky: Vec<_> = y
                .keys()
                .filter(|k| at.is_empty() && !ADDED.contains(&k.as_str()) || !at.is_empty())
                .collect();
            if kx != ky {
                out.push(format!("{at}: fields {kx:?} became {ky:?}"));
                return;
            }
            for (k, v) in x {
                if k == "seconds" {
                    continue;
                }
                compare(&format!("{at}.{k}"), v, &y[k], out);
            }
        }
        (Value::Array(x), Value::Array(y)) => {
            if x.len() != y.len() {
                out.push(format!("{at}: {} entries became {}", x.len(), y.len()));
                return;
            }
            for (i, (u, v)) in x.iter().zip(y).enumerate() {
                compare(&format!("{at}[{i}]"), u, v, out);
            }
        }
        (Value::Number(x), Value::Number(y)) if x.is_f64() || y.is_f64() => {
            let (u, v) = (x.as_f64().unwrap(), y.as_f64().unwrap());
            if (u - v).abs() > 1e-9 * u.abs().max(v.abs()) {
                out.push(format!("{at}: {u} became {v}"));
            }
        }
        _ if a != b => out.push(format!("{at}: {a} became {b}")),
        _ => {}
    }
}

#[test]
fn dinosaur_default_strategy() {
    run("dino_default", &[]);
}

#[test]
fn dinosaur_paper_run() {
    run("dino_paper", &["--strategy", "paper", "--gauge-axis", "y"]);
}

#[test]
fn bal_file() {
    run("bal", &["data/bal/dubrovnik-3-7-pre.txt"]);
}

#[test]
fn bal_file_iterative_huber() {
    run(
        "bal_iter_huber",
        &[
            "data/bal/dubrovnik-3-7-pre.txt",
            "--linear-solver",
            "iterative",
            "--loss",
            "huber:1",
        ],
    );
}

#[test]
fn colmap_model() {
    run("colmap", &["data/colmap-maupertuis"]);
}
