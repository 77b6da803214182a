//! Under an address-space limit (`ulimit -v`) a solve either runs or says it
//! is out of memory; it never aborts (issue 15).
#![cfg(target_os = "linux")]

use std::process::{Command, Output};
mod common;
use common::scratch;

/// `lieba ARGS` under `ulimit -v KIB`, in `dir`.
fn lieba_limited(kib: u64, args: &str, dir: &std::path::Path) -> Output {
    let script = format!("ulimit -v {kib} && exec \"$0\" {args}");
    Command::new("sh")
        .arg("-c")
        .arg(script)
        .arg(env!("CARGO_BIN_EXE_lieba"))
        .current_dir(dir)
        .env_remove("RUST_BACKTRACE")
        // The threads' stacks are 2 MiB unless this says otherwise.
        .env_remove("RUST_MIN_STACK")
        .output()
        .unwrap()
}

/// faer's matrix multiply kept a buffer of 2 × (the whole L3 × the cores)
/// per thread: 64 MiB on a machine reporting 32 MiB of L3, 960 MiB on one
/// reporting 480 MiB, so the dinosaur with 8 threads aborted under 600 MB
/// (and with 2 threads under 1 GB). Capped (vendor/README.md), 8 threads fit.
#[test]
fn the_dinosaur_solves_with_eight_threads_in_600_mb_of_address_space() {
    let dir = scratch("dino");
    let out = lieba_limited(
        600_000,
        "solve --linear-solver dense --threads 8 --threads-exact --json summary.json",
        &dir,
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{:?}: {stderr}", out.status);
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!(json["threads"], 8);
    assert!(json["final_cost"].as_f64().unwrap() < 0.13, "{json}");
}

/// A problem that cannot fit: one line naming the failed allocation and the
/// limit, exit status 1, no abort, and no output under the output's name.
#[test]
fn a_problem_beyond_the_limit_is_an_out_of_memory_error() {
    let dir = scratch("oom");
    let made = Command::new(env!("CARGO_BIN_EXE_lieba"))
        .args([
            "synthetic",
            "--cameras",
            "20",
            "--points",
            "100000",
            "big.bal",
        ])
        .current_dir(&dir)
        .output()
        .unwrap();
    assert!(made.status.success());
    // One thread, so that an allocation is what usually fails; but even one
    // worker's stack can be what crosses the limit (it did, once in a full
    // suite run), and then the message is the threads' (the test below),
    // which names the limit as well.
    let out = lieba_limited(
        120_000,
        "solve big.bal --threads 1 --output refined.bal",
        &dir,
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{:?}: {stderr}", out.status);
    assert!(
        stderr.contains("lieba: error: out of memory: an allocation of ")
            || stderr.contains("lieba: error: cannot start 1 thread: "),
        "{stderr}"
    );
    assert!(stderr.contains("limited to 122880000 bytes"), "{stderr}");
    assert!(!stderr.contains("backtrace"), "{stderr}");
    assert!(!dir.join("refined.bal").exists());
}

/// Threads that cannot start under the limit (64 stacks of 2 MiB do not fit
/// in 150 MB beside the binary): the message names the limit as the likely
/// cause, rather than only "Resource temporarily unavailable".
#[test]
fn threads_beyond_the_limit_are_an_out_of_memory_error() {
    let dir = scratch("threads");
    let out = lieba_limited(
        150_000,
        "solve --linear-solver dense --threads 64 --threads-exact --json summary.json",
        &dir,
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{:?}: {stderr}", out.status);
    assert!(
        stderr.contains("lieba: error: cannot start 64 threads: "),
        "{stderr}"
    );
    assert!(stderr.contains("(likely out of memory: "), "{stderr}");
    assert!(stderr.contains("limited to 153600000 bytes"), "{stderr}");
    assert!(!dir.join("summary.json").exists());
}
