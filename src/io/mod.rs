//! File input and output: [`bounded`] reads, [`owned`] in-place files, [`staged`] output folders.
//! File output helpers: everything nerfpp writes goes through [`write_atomic`] (or
//! [`write_atomic_with`] for encoders that stream), so a killed run never leaves a half-written
//! file under the final name, and a file that was renamed into place survives a power loss.

pub mod bounded;
pub mod owned;
pub mod staged;

use std::hash::{BuildHasher, Hasher};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

static COUNTER: AtomicU64 = AtomicU64::new(0);

/// A number nobody can predict: std's per-process random hash keys over a counter and the
/// clock. Temporary names carry it, so a link planted at a guessed name is never met.
pub(crate) fn unpredictable() -> u64 {
    let mut h = std::collections::hash_map::RandomState::new().build_hasher();
    h.write_u64(COUNTER.fetch_add(1, Ordering::Relaxed));
    if let Ok(t) = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH) {
        h.write_u128(t.as_nanos());
    }
    h.finish()
}

/// The folder holding `path` (`.` for a bare name).
pub(crate) fn parent_of(path: &Path) -> &Path {
    path.parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."))
}

/// The temporary name a write of `path` goes through: `.NAME.PID-R.tmp` beside it (hidden,
/// R a random 64-bit number: unique per write and not guessable, so nobody can plant a link
/// there beforehand; the file is created with `create_new` anyway, which never follows one).
pub fn temp_name(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    parent_of(path).join(format!(
        ".{name}.{}-{}.tmp",
        std::process::id(),
        unpredictable()
    ))
}

/// Creates a new file at `path`, failing if anything (a file, a symbolic link) is there:
/// `O_CREAT | O_EXCL`, which never follows a link.
pub fn create_new(path: &Path) -> std::io::Result<std::fs::File> {
    std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(path)
}

/// Whether `file_name` is a temporary file of a write of `target` (any process).
fn is_temp_of(file_name: &str, target: Option<&str>) -> bool {
    let Some(rest) = file_name.strip_prefix('.') else {
        return false;
    };
    if !rest.ends_with(".tmp") {
        return false;
    }
    // The suffix temp_name adds: `.PID-N.tmp`.
    let suffix_ok = |r: &str| {
        r.strip_prefix('.')
            .and_then(|r| r.strip_suffix(".tmp"))
            .and_then(|r| r.split_once('-'))
            .is_some_and(|(pid, n)| {
                !pid.is_empty()
                    && !n.is_empty()
                    && pid.bytes().all(|b| b.is_ascii_digit())
                    && n.bytes().all(|b| b.is_ascii_digit())
            })
    };
    match target {
        Some(t) => rest.strip_prefix(t).is_some_and(suffix_ok),
        None => rest
            .char_indices()
            .filter(|&(_, c)| c == '.')
            .any(|(i, _)| i > 0 && suffix_ok(&rest[i..])),
    }
}

/// fsyncs the directory holding `path`, so a rename into it is durable.
pub fn sync_dir(path: &Path) -> std::io::Result<()> {
    std::fs::File::open(parent_of(path))?.sync_all()
}

/// Writes `path` through a temporary file in the same directory: `write` fills it, then fsync,
/// rename, fsync of the directory. On any error the temporary file is removed.
pub fn write_atomic_with(
    path: &Path,
    write: impl FnOnce(&mut std::fs::File) -> std::io::Result<()>,
) -> std::io::Result<()> {
    if path.file_name().is_none() {
        return Err(std::io::Error::other("path has no file name"));
    }
    let tmp = temp_name(path);
    let result = (|| {
        let mut f = create_new(&tmp)?;
        write(&mut f)?;
        f.sync_all()?;
        drop(f);
        std::fs::rename(&tmp, path)?;
        sync_dir(path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// Moves a finished temporary file (written by another program, e.g. ffmpeg) into place: fsync,
/// rename, fsync of the directory.
pub fn commit(tmp: &Path, path: &Path) -> std::io::Result<()> {
    std::fs::OpenOptions::new()
        .read(true)
        .open(tmp)?
        .sync_all()?;
    std::fs::rename(tmp, path)?;
    sync_dir(path)
}

/// Writes `bytes` to `path` atomically (see [`write_atomic_with`]).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    write_atomic_with(path, |f| f.write_all(bytes))
}

/// Removes the temporary files a killed write of `target` left (any process's).
pub fn remove_temp_files_of(target: &Path) {
    let Some(name) = target.file_name().map(|n| n.to_string_lossy().into_owned()) else {
        return;
    };
    remove_matching(parent_of(target), Some(&name));
}

/// Removes every temporary file of [`write_atomic`] in `dir` (for a folder with one writer,
/// such as a training run's). Nothing is removed through a `dir` that is a symbolic link: the
/// writer's own folder is never one.
pub fn remove_temp_files(dir: &Path) {
    if std::fs::symlink_metadata(dir).is_ok_and(|m| m.file_type().is_symlink()) {
        return;
    }
    remove_matching(dir, None);
}

fn remove_matching(dir: &Path, target: Option<&str>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        if is_temp_of(&name, target) && e.file_type().map(|t| t.is_file()).unwrap_or(false) {
            let _ = std::fs::remove_file(e.path());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn temp_names_are_recognised_per_target() {
        let t = temp_name(Path::new("/x/00001.png"));
        let n = t.file_name().unwrap().to_string_lossy().into_owned();
        assert!(is_temp_of(&n, Some("00001.png")));
        assert!(!is_temp_of(&n, Some("00001")));
        assert!(!is_temp_of(&n, Some("0000")));
        assert!(is_temp_of(&n, None));
        assert!(!is_temp_of("00001.png", None));
        assert!(!is_temp_of(".hidden", None));
    }

    #[test]
    fn atomic_write_replaces_and_leaves_no_temporary() {
        let dir = std::env::temp_dir().join(format!("nerfpp-io-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("a.txt");
        write_atomic(&p, b"one").unwrap();
        write_atomic(&p, b"two").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"two");
        let err = write_atomic_with(&p, |_| Err(std::io::Error::other("encoder failed")));
        assert!(err.is_err());
        assert_eq!(
            std::fs::read(&p).unwrap(),
            b"two",
            "a failed write keeps the old file"
        );
        std::fs::write(dir.join(".a.txt.1-2.tmp"), b"left by a kill").unwrap();
        remove_temp_files_of(&p);
        let names: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, vec![std::ffi::OsString::from("a.txt")]);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn temporary_names_are_unpredictable_and_never_follow_a_link() {
        let dir = std::env::temp_dir().join(format!("nerfpp-io-link-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let target = dir.join("victim.txt");
        std::fs::write(&target, b"precious").unwrap();
        let p = dir.join("out.png");
        let (a, b) = (temp_name(&p), temp_name(&p));
        assert_ne!(a, b);
        // Not the old counter scheme: the part after the pid is no small number.
        let n = a.file_name().unwrap().to_string_lossy().into_owned();
        let r: u64 = n
            .rsplit('-')
            .next()
            .unwrap()
            .trim_end_matches(".tmp")
            .parse()
            .unwrap();
        assert!(r > 1_000_000, "{n}");
        // A link where the temporary file goes: create_new refuses it, the target is untouched.
        #[cfg(unix)]
        {
            std::os::unix::fs::symlink(&target, &a).unwrap();
            assert!(create_new(&a).is_err());
            assert_eq!(std::fs::read(&target).unwrap(), b"precious");
            // A link at the final name is replaced, not written through.
            std::fs::remove_file(&a).unwrap();
            std::os::unix::fs::symlink(&target, &p).unwrap();
            write_atomic(&p, b"frame").unwrap();
            assert_eq!(std::fs::read(&target).unwrap(), b"precious");
            assert_eq!(std::fs::read(&p).unwrap(), b"frame");
            assert!(!std::fs::symlink_metadata(&p)
                .unwrap()
                .file_type()
                .is_symlink());
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}
