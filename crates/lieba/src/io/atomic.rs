//! Outputs are written to a temporary name beside their target and renamed
//! into place, so a reader never sees a half-written file.

use crate::error::{Error, Result};
use std::io::Write;
use std::path::Path;

/// Writes `contents` to `path` atomically (same directory, then rename).
///
/// A symbolic link is followed (the file it names is replaced, the link
/// stays). A target that exists and is not a regular file — a device such
/// as /dev/stdout, a pipe — cannot be replaced by a rename; it is written
/// in place.
pub fn write(path: &Path, contents: &[u8]) -> Result<()> {
    write_with(path, |f| f.write_all(contents))
}

/// As [`write`], the contents streamed by `fill` (through a buffer), so
/// that a large output need not be held whole.
pub fn write_with(
    path: &Path,
    mut fill: impl FnMut(&mut dyn Write) -> std::io::Result<()>,
) -> Result<()> {
    let mut buffered = |f: std::fs::File| -> std::io::Result<std::fs::File> {
        let mut w = std::io::BufWriter::with_capacity(1 << 20, f);
        fill(&mut w)?;
        w.into_inner().map_err(|e| e.into_error())
    };
    if let Ok(meta) = std::fs::metadata(path) {
        if !meta.is_file() {
            return std::fs::OpenOptions::new()
                .write(true)
                .open(path)
                .and_then(|f| buffered(f).and_then(|mut f| f.flush()))
                .map_err(|e| Error::io(path, e));
        }
    }
    let resolved;
    let path = match std::fs::symlink_metadata(path) {
        Ok(m) if m.file_type().is_symlink() => {
            let target = std::fs::read_link(path).map_err(|e| Error::io(path, e))?;
            resolved = match path.parent() {
                Some(dir) if target.is_relative() => dir.join(target),
                _ => target,
            };
            resolved.as_path()
        }
        _ => path,
    };
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "output".into());
    let tmp = dir.join(format!(".{name}.tmp-{}", std::process::id()));
    let result = (|| {
        let f = buffered(std::fs::File::create(&tmp)?)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    result.map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        Error::io(path, e)
    })
}

/// Checks, before any work is done, that `path` can be written: a file is
/// created and removed beside it (for `directory`, inside it, or inside the
/// nearest ancestor that exists, since the directory will be created). A
/// device or other non-regular file that exists is opened for writing.
pub fn probe(path: &Path, directory: bool) -> Result<()> {
    if !directory {
        if let Ok(meta) = std::fs::metadata(path) {
            if meta.is_dir() {
                return Err(Error::io(
                    path,
                    std::io::Error::new(std::io::ErrorKind::IsADirectory, "is a directory"),
                ));
            }
            if !meta.is_file() {
                return std::fs::OpenOptions::new()
                    .write(true)
                    .open(path)
                    .map(drop)
                    .map_err(|e| Error::io(path, e));
            }
        }
    } else if path.exists() && !path.is_dir() {
        return Err(Error::io(
            path,
            std::io::Error::new(
                std::io::ErrorKind::NotADirectory,
                "exists and is not a directory",
            ),
        ));
    }
    let start = if directory {
        path
    } else {
        path.parent().unwrap_or(Path::new(""))
    };
    let mut dir = start;
    while !dir.as_os_str().is_empty() && !dir.is_dir() {
        // A file where a directory is needed: the path cannot be made.
        if dir.exists() {
            return Err(Error::io(
                path,
                std::io::Error::new(
                    std::io::ErrorKind::NotADirectory,
                    format!("{} is a file, not a directory", dir.display()),
                ),
            ));
        }
        if !directory {
            // A file's directory is not created: it must exist.
            return Err(Error::io(
                path,
                std::io::Error::new(
                    std::io::ErrorKind::NotFound,
                    format!("the directory {} does not exist", dir.display()),
                ),
            ));
        }
        dir = dir.parent().unwrap_or(Path::new(""));
    }
    let dir = if dir.as_os_str().is_empty() {
        Path::new(".")
    } else {
        dir
    };
    let tmp = dir.join(format!(".lieba-probe-{}", std::process::id()));
    std::fs::File::create(&tmp).map_err(|e| Error::io(path, e))?;
    let _ = std::fs::remove_file(&tmp);
    Ok(())
}

#[cfg(all(test, unix))]
mod tests {
    use std::path::Path;

    #[test]
    fn links_are_followed_and_devices_written_in_place() {
        let d = std::env::temp_dir().join(format!("lieba-atomic-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        let link = d.join("link.json");
        std::os::unix::fs::symlink("real.json", &link).unwrap();
        super::write(&link, b"{}").unwrap();
        assert!(std::fs::symlink_metadata(&link)
            .unwrap()
            .file_type()
            .is_symlink());
        assert_eq!(std::fs::read(d.join("real.json")).unwrap(), b"{}");
        // A device is written, not replaced by a regular file.
        super::write(std::path::Path::new("/dev/null"), b"x").unwrap();
        assert!(!std::fs::metadata("/dev/null").unwrap().is_file());
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn probes_find_unwritable_outputs_before_any_work() {
        use std::os::unix::fs::PermissionsExt;
        let d = std::env::temp_dir().join(format!("lieba-probe-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        assert!(super::probe(&d.join("a.json"), false).is_ok());
        assert!(super::probe(&d.join("new/deeper"), true).is_ok());
        assert!(
            !d.join("new").exists(),
            "a probe creates nothing that stays"
        );
        let e = super::probe(&d.join("missing/a.json"), false).unwrap_err();
        assert!(e.to_string().contains("does not exist"), "{e}");
        assert!(
            super::probe(&d, false).is_err(),
            "a directory is not a file"
        );
        std::fs::write(d.join("f"), b"").unwrap();
        assert!(
            super::probe(&d.join("f"), true).is_err(),
            "a file is not a directory"
        );
        let ro = d.join("ro");
        std::fs::create_dir_all(&ro).unwrap();
        std::fs::set_permissions(&ro, std::fs::Permissions::from_mode(0o555)).unwrap();
        // root may write anywhere: only check where permissions bind.
        if std::fs::File::create(ro.join("x")).is_err() {
            assert!(super::probe(&ro.join("a.json"), false).is_err());
            assert!(super::probe(&ro.join("out"), true).is_err());
        }
        std::fs::set_permissions(&ro, std::fs::Permissions::from_mode(0o755)).unwrap();
        assert!(super::probe(Path::new("/dev/null"), false).is_ok());
        let _ = std::fs::remove_dir_all(&d);
    }
}
