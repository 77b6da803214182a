// Scratch directories for tests, shared by the tests of the workspace:
// test files include it with `#[path]`, unit tests with `include!` (plain
// comments here, as an included file cannot have inner doc comments).

use std::path::{Path, PathBuf};

/// A new empty directory `<temp>/<prefix>-<pid>-<n>-<name>`: unique to
/// this process (test files run at once) and to this call (tests of one
/// file run at once on threads, and two may ask for the same name).
pub fn scratch_dir(prefix: &str, name: &str) -> Scratch {
    static CALLS: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let n = CALLS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let d = std::env::temp_dir().join(format!("{prefix}-{}-{n}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    Scratch(d)
}

/// A test's scratch directory: removed when the test is done with it,
/// kept when the test fails (to look at what it wrote).
pub struct Scratch(PathBuf);

impl Drop for Scratch {
    fn drop(&mut self) {
        if !std::thread::panicking() {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

impl std::ops::Deref for Scratch {
    type Target = Path;
    fn deref(&self) -> &Path {
        &self.0
    }
}

impl AsRef<Path> for Scratch {
    fn as_ref(&self) -> &Path {
        &self.0
    }
}

impl AsRef<std::ffi::OsStr> for Scratch {
    fn as_ref(&self) -> &std::ffi::OsStr {
        self.0.as_os_str()
    }
}
