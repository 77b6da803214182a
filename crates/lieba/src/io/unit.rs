//! A multi-file output (a COLMAP model, a VGG sequence's outputs) written as
//! one unit: the files go to a fresh sibling directory, which then takes
//! the old directory's place by one atomic exchange of the two names
//! (Linux `renameat2(RENAME_EXCHANGE)`), so that after a crash at any
//! instant the directory holds the complete old model or the complete new
//! one, never a mix:
//!
//! * until the exchange, `DIR` is untouched (the old model, complete) and
//!   the new files are in `.NAME.lieba-new-PID` beside it;
//! * from the exchange on, `DIR` is the new model, complete; the old one is
//!   in `.NAME.lieba-new-PID` until it is removed.
//!
//! Entries of the old directory that are not a model's files (a user's
//! own files) are carried over: files by a hard link (a copy across
//! devices), subdirectories moved into the new one just before the
//! exchange. A model's files (cameras, images, points3D, rigs, frames in
//! either encoding, points.ply) are the unit's: an old text model is not
//! kept beside a new binary one. Where the exchange is not supported (a file system without
//! it, another OS), the old directory is first renamed aside to
//! `.NAME.lieba-old-PID` and the new one renamed into place: between the
//! two renames `DIR` does not exist, and the old model is complete in
//! `.NAME.lieba-old-PID`.
//!
//! One writer at a time: `.NAME.lieba-lock` beside `DIR` is locked
//! (`flock`) for the whole write; a second writer is refused with a clear
//! message. The lock is released when its process ends, however it ends.
//! Leftovers of a killed run (`.NAME.lieba-new-*`, `.NAME.lieba-old-*`
//! beside `DIR`, `.FILE.tmp-PID` of a single-file write whose process is
//! gone) are removed by the next write there, which says so.

use crate::error::{Error, Result};
use std::path::{Path, PathBuf};

/// The lock of one output directory, held until dropped.
struct Lock(#[allow(dead_code)] std::fs::File);

fn io(path: &Path, e: std::io::Error) -> Error {
    Error::io(path, e)
}

fn lock(parent: &Path, name: &str, dir: &Path) -> Result<Lock> {
    let path = parent.join(format!(".{name}.lieba-lock"));
    let file = std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(&path)
        .map_err(|e| io(&path, e))?;
    #[cfg(unix)]
    {
        use std::os::unix::io::AsRawFd;
        // SAFETY: flock on a descriptor this function owns.
        let r = unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) };
        if r != 0 {
            let e = std::io::Error::last_os_error();
            if e.raw_os_error() == Some(libc::EWOULDBLOCK) {
                return Err(Error::io(
                    dir,
                    std::io::Error::new(
                        std::io::ErrorKind::WouldBlock,
                        format!(
                            "another process is writing this output now (it holds {}); \
                             wait for it to finish, or write elsewhere",
                            path.display()
                        ),
                    ),
                ));
            }
            return Err(io(&path, e));
        }
    }
    Ok(Lock(file))
}

/// Whether process `pid` is alive (on other systems: assumed so).
fn alive(pid: u32) -> bool {
    #[cfg(unix)]
    {
        if pid == std::process::id() {
            return true;
        }
        // SAFETY: signal 0 only checks that the process exists.
        let r = unsafe { libc::kill(pid as libc::pid_t, 0) };
        r == 0 || std::io::Error::last_os_error().raw_os_error() != Some(libc::ESRCH)
    }
    #[cfg(not(unix))]
    {
        let _ = pid;
        true
    }
}

/// The pid at the end of a temporary's name (`…-PID`).
fn pid_of(name: &str) -> Option<u32> {
    name.rsplit('-').next()?.parse().ok()
}

/// Removes what killed runs left beside `dir` and in it; returns a warning
/// naming them, if any. Called with the lock held.
pub(crate) fn clean_leftovers(parent: &Path, name: &str, dir: &Path) -> Vec<String> {
    let mut removed = Vec::new();
    let prefixes = [format!(".{name}.lieba-new-"), format!(".{name}.lieba-old-")];
    if let Ok(entries) = std::fs::read_dir(parent) {
        for e in entries.flatten() {
            let n = e.file_name().to_string_lossy().into_owned();
            if prefixes.iter().any(|p| n.starts_with(p.as_str())) {
                let p = e.path();
                if std::fs::remove_dir_all(&p).is_ok() {
                    removed.push(p);
                }
            }
        }
    }
    for d in [dir, parent] {
        removed.extend(clean_file_temporaries(d));
    }
    if removed.is_empty() {
        return Vec::new();
    }
    vec![format!(
        "removed what an earlier run that was killed left: {}",
        removed
            .iter()
            .map(|p| p.display().to_string())
            .collect::<Vec<_>>()
            .join(", ")
    )]
}

/// `.NAME.tmp-PID` files of single-file writes in `dir` whose process is
/// gone: removed, and returned.
pub(crate) fn clean_file_temporaries(dir: &Path) -> Vec<PathBuf> {
    let mut removed = Vec::new();
    let Ok(entries) = std::fs::read_dir(dir) else {
        return removed;
    };
    for e in entries.flatten() {
        let n = e.file_name().to_string_lossy().into_owned();
        if !n.starts_with('.') || !n.contains(".tmp-") {
            continue;
        }
        if let Some(pid) = pid_of(&n) {
            if !alive(pid) && std::fs::remove_file(e.path()).is_ok() {
                removed.push(e.path());
            }
        }
    }
    removed
}

/// Where `path` really is: a symbolic link's target (relative to the
/// link's directory).
fn follow(path: &Path) -> PathBuf {
    match std::fs::symlink_metadata(path) {
        Ok(m) if m.file_type().is_symlink() => match std::fs::read_link(path) {
            Ok(t) if t.is_relative() => path.parent().unwrap_or(Path::new(".")).join(t),
            Ok(t) => t,
            Err(_) => path.to_path_buf(),
        },
        _ => path.to_path_buf(),
    }
}

/// Writes the directory `dir` as one unit (see the module documentation):
/// `fill` writes the files into the fresh directory it is given. Returns
/// warnings (leftovers removed).
pub fn write_dir(dir: &Path, fill: impl FnOnce(&Path) -> Result<()>) -> Result<Vec<String>> {
    let dir = follow(dir);
    let name = dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .ok_or_else(|| {
            io(
                &dir,
                std::io::Error::new(std::io::ErrorKind::InvalidInput, "has no directory name"),
            )
        })?;
    let parent = match dir.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    std::fs::create_dir_all(&parent).map_err(|e| io(&parent, e))?;
    if dir.exists() && !dir.is_dir() {
        return Err(io(
            &dir,
            std::io::Error::new(
                std::io::ErrorKind::NotADirectory,
                "exists and is not a directory",
            ),
        ));
    }
    let _lock = lock(&parent, &name, &dir)?;
    let warnings = clean_leftovers(&parent, &name, &dir);
    let fresh = parent.join(format!(".{name}.lieba-new-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&fresh);
    std::fs::create_dir(&fresh).map_err(|e| io(&fresh, e))?;
    let result = (|| {
        fill(&fresh)?;
        if dir.is_dir() {
            carry_over(&dir, &fresh)?;
        }
        sync_dir(&fresh);
        replace(&fresh, &dir, &parent, &name)?;
        sync_dir(&parent);
        Ok(())
    })();
    if result.is_err() {
        let _ = std::fs::remove_dir_all(&fresh);
    }
    result.map(|()| warnings)
}

/// The files of a model (either encoding) and its point cloud: the new
/// unit replaces them all, so an old text model is not kept beside a new
/// binary one.
pub const MODEL_FILES: [&str; 11] = [
    "cameras.txt",
    "images.txt",
    "points3D.txt",
    "rigs.txt",
    "frames.txt",
    "cameras.bin",
    "images.bin",
    "points3D.bin",
    "rigs.bin",
    "frames.bin",
    "points.ply",
];

/// Entries of `old` that `new` does not have, other than a model's files:
/// files hard-linked (copied when that fails), directories moved. lieba's
/// own temporaries are left.
fn carry_over(old: &Path, new: &Path) -> Result<()> {
    for e in std::fs::read_dir(old).map_err(|e| io(old, e))?.flatten() {
        let n = e.file_name();
        let s = n.to_string_lossy();
        if s.starts_with('.') && (s.contains(".tmp-") || s.contains(".lieba-")) {
            continue;
        }
        if MODEL_FILES.contains(&s.as_ref()) {
            continue;
        }
        let target = new.join(&n);
        if std::fs::symlink_metadata(&target).is_ok() {
            continue;
        }
        let src = e.path();
        let kind = e.file_type().map_err(|e| io(&src, e))?;
        if kind.is_dir() {
            std::fs::rename(&src, &target).map_err(|e| io(&src, e))?;
        } else if kind.is_symlink() {
            let t = std::fs::read_link(&src).map_err(|e| io(&src, e))?;
            #[cfg(unix)]
            std::os::unix::fs::symlink(t, &target).map_err(|e| io(&target, e))?;
            #[cfg(not(unix))]
            let _ = t;
        } else if std::fs::hard_link(&src, &target).is_err() {
            std::fs::copy(&src, &target).map_err(|e| io(&src, e))?;
        }
    }
    Ok(())
}

fn sync_dir(dir: &Path) {
    if let Ok(f) = std::fs::File::open(dir) {
        let _ = f.sync_all();
    }
}

/// `fresh` takes `dir`'s place; the old directory is removed.
fn replace(fresh: &Path, dir: &Path, parent: &Path, name: &str) -> Result<()> {
    if !dir.exists() {
        return std::fs::rename(fresh, dir).map_err(|e| io(dir, e));
    }
    #[cfg(target_os = "linux")]
    {
        use std::ffi::CString;
        use std::os::unix::ffi::OsStrExt;
        let a = CString::new(fresh.as_os_str().as_bytes()).map_err(|_| nul(fresh))?;
        let b = CString::new(dir.as_os_str().as_bytes()).map_err(|_| nul(dir))?;
        // SAFETY: two NUL-terminated paths, relative to the cwd.
        let r = unsafe {
            libc::renameat2(
                libc::AT_FDCWD,
                a.as_ptr(),
                libc::AT_FDCWD,
                b.as_ptr(),
                libc::RENAME_EXCHANGE,
            )
        };
        if r == 0 {
            // `fresh` now names the old model.
            let _ = std::fs::remove_dir_all(fresh);
            return Ok(());
        }
        let e = std::io::Error::last_os_error();
        let unsupported = matches!(
            e.raw_os_error(),
            Some(libc::EINVAL) | Some(libc::ENOSYS) | Some(libc::EOPNOTSUPP)
        );
        if !unsupported {
            return Err(io(dir, e));
        }
    }
    let aside = parent.join(format!(".{name}.lieba-old-{}", std::process::id()));
    std::fs::rename(dir, &aside).map_err(|e| io(dir, e))?;
    if let Err(e) = std::fs::rename(fresh, dir) {
        let _ = std::fs::rename(&aside, dir);
        return Err(io(dir, e));
    }
    let _ = std::fs::remove_dir_all(&aside);
    Ok(())
}

#[cfg(target_os = "linux")]
fn nul(path: &Path) -> Error {
    io(
        path,
        std::io::Error::new(std::io::ErrorKind::InvalidInput, "contains a NUL byte"),
    )
}
