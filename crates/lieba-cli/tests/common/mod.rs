//! What the CLI's test files share: running the binary and a scratch
//! directory per test.
#![allow(dead_code)] // each test file uses what it needs

#[path = "../../../lieba/tests/common/scratch.rs"]
mod scratch;
pub use scratch::{scratch_dir, Scratch};
use std::ffi::OsStr;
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
pub fn scratch(name: &str) -> Scratch {
    scratch_dir("lieba-cli-test", name)
}

/// A solve that ran to its end: exit status 0, or 3 when its one doubt is
/// the `--max-iterations` limit the test set to keep it short (the summary
/// then says so: docs/cli.md, "Exit status and honest stops").
pub fn finished(o: &Output) -> bool {
    let err = String::from_utf8_lossy(&o.stderr);
    o.status.success()
        || o.status.code() == Some(3)
            && err.contains("stopped at max_iterations")
            && err.contains("the result is doubtful (1 doubt)")
}
