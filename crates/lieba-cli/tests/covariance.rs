//! `lieba solve --covariance`: what it writes and prints, and its refusals
//! before any solve.

mod common;
use common::{lieba, scratch};

#[test]
fn the_dinosaurs_covariance_is_written_and_summarised() {
    let d = scratch("dino");
    let out = d.join("cov.json");
    let o = lieba(&[
        "solve",
        "--quiet",
        "--max-iterations",
        "20",
        "--covariance",
        out.to_str().unwrap(),
        "--cross",
        "c0:p1",
    ]);
    assert!(
        common::finished(&o),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        stdout.contains("covariance   gauge minimum-trace, σ"),
        "{stdout}"
    );
    let c: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(c["gauge"], "minimum-trace");
    assert_eq!(c["cameras"].as_array().unwrap().len(), 36);
    assert_eq!(c["points"].as_array().unwrap().len(), 4983);
    assert_eq!(c["cross"][0]["covariance"].as_array().unwrap().len(), 9);
    // No NaN (JSON null) anywhere in the blocks.
    let text = std::fs::read_to_string(&out).unwrap();
    assert!(
        !text.contains(": null") && !text.contains("null,") && !text.contains("null]"),
        "a NaN was written"
    );
}

#[test]
fn bad_covariance_arguments_are_refused_before_solving() {
    let d = scratch("bad");
    let out = d.join("cov.json");
    let path = out.to_str().unwrap();
    for (args, says) in [
        (vec!["--sigma", "-1"], "sigma"),
        (vec!["--cross", "c99:c0"], "cameras 0 to 35"),
        (vec!["--cross", "c0-p1"], "pairs A:B"),
    ] {
        let mut all = vec!["solve", "--quiet", "--covariance", path];
        all.extend(args);
        let o = lieba(&all);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{err}");
        assert!(err.contains(says), "{err}");
        // Refused before the solve: no iteration table, nothing written.
        assert!(
            o.stdout.is_empty(),
            "{}",
            String::from_utf8_lossy(&o.stdout)
        );
        assert!(!out.exists());
    }
    let o = lieba(&[
        "solve",
        "--quiet",
        "--covariance",
        "/nonexistent-lieba-dir/c.json",
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(o.stdout.is_empty());
}
