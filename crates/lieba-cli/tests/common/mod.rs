//! What the CLI's test files share: running the binary and a scratch
//! directory per test.
#![allow(dead_code)] // each test file uses what it needs

use std::ffi::OsStr;
use std::path::PathBuf;
use std::process::{Command, Output};

/// `lieba ARGS`, run to the end.
pub fn lieba<S: AsRef<OsStr>>(args: &[S]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_lieba"))
        .args(args)
        .output()
        .unwrap()
}

/// A new empty directory for the test `name` (unique to this test binary's
/// process, so test files running at once do not meet).
pub fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("lieba-cli-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}
