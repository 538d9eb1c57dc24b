//! Folder locks: a folder two processes could share (a training run, a render's output) is held
//! by one `nerfpp` at a time. The lock is an advisory `flock` on `DIR/.nerfpp.lock`, which the
//! kernel releases when the process ends however it ends (kill -9 included), so a killed run
//! never leaves a stale lock; the holder writes its pid and command into the file, which the
//! refusal quotes.
//!
//! Sharded renders (`render --shard K/N`) share their output folder: each takes the folder lock
//! shared and its own shard's lock (`.nerfpp.shard-K-of-N.lock`) exclusively, so shards run side
//! by side, a second copy of one shard is refused, and an unsharded job (which takes the folder
//! lock exclusively) waits for none of them but is refused while any runs.

use std::fs::File;
use std::io::{Read as _, Seek as _, Write as _};
use std::path::{Path, PathBuf};

/// The file the folder lock lives in.
pub const LOCK_FILE: &str = ".nerfpp.lock";

#[derive(Debug, thiserror::Error)]
pub enum LockError {
    #[error("{dir} is in use by another nerfpp process ({holder}); wait for it to finish, or use another folder")]
    Held { dir: PathBuf, holder: String },
    #[error("{0}: not a nerfpp lock file (its content is someone else's); it is left as it is: remove it, or use another folder")]
    Foreign(PathBuf),
    #[error("{path}: cannot lock: {cause}")]
    Io {
        path: PathBuf,
        cause: std::io::Error,
    },
}

/// A held folder lock; dropping it releases the lock (the file stays, empty of meaning).
#[derive(Debug)]
pub struct FolderLock {
    _files: Vec<File>,
}

/// Opens (creating) a lock file: never through a symbolic link, never a file with another name
/// (`crate::io::owned`), and never one whose content is not a lock's (`pid N, nerfpp …`, or
/// empty), which is left untouched rather than stamped over.
fn open(path: &Path) -> Result<File, LockError> {
    let io = |cause| LockError::Io {
        path: path.into(),
        cause,
    };
    let mut f = crate::io::owned::open_rw(path).map_err(io)?;
    let mut head = String::new();
    let read = (&mut f).take(4096).read_to_string(&mut head);
    if read.is_err() || !(head.is_empty() || head.starts_with("pid ")) {
        return Err(LockError::Foreign(path.into()));
    }
    Ok(f)
}

/// Who holds the lock in `f`, as its holder wrote it.
fn holder(f: &mut File) -> String {
    let mut s = String::new();
    let _ = f.rewind();
    let _ = f.take(4096).read_to_string(&mut s);
    let s = s.trim();
    if s.is_empty() {
        "pid unknown".into()
    } else {
        s.to_string()
    }
}

/// Records this process in a lock file it holds exclusively.
fn stamp(f: &mut File, what: &str) {
    let _ = f.set_len(0);
    let _ = f.rewind();
    let _ = write!(f, "pid {}, nerfpp {what}", std::process::id());
    let _ = f.flush();
}

fn try_take(f: &mut File, dir: &Path, path: &Path, shared: bool) -> Result<(), LockError> {
    let r = if shared {
        f.try_lock_shared()
    } else {
        f.try_lock()
    };
    match r {
        Ok(()) => Ok(()),
        Err(std::fs::TryLockError::WouldBlock) => Err(LockError::Held {
            dir: dir.into(),
            holder: holder(f),
        }),
        Err(std::fs::TryLockError::Error(cause)) => Err(LockError::Io {
            path: path.into(),
            cause,
        }),
    }
}

impl FolderLock {
    /// Takes `dir` (created if missing) for this process alone; `what` (`train`, `render`)
    /// names the holder to a process that is refused. Never waits.
    pub fn exclusive(dir: &Path, what: &str) -> Result<Self, LockError> {
        std::fs::create_dir_all(dir).map_err(|cause| LockError::Io {
            path: dir.into(),
            cause,
        })?;
        let path = dir.join(LOCK_FILE);
        let mut f = open(&path)?;
        try_take(&mut f, dir, &path, false)?;
        stamp(&mut f, what);
        Ok(Self { _files: vec![f] })
    }

    /// Takes `dir` shared with the other shards of a job, and shard `k` of `n` alone.
    pub fn shard(dir: &Path, k: usize, n: usize, what: &str) -> Result<Self, LockError> {
        if n <= 1 {
            return Self::exclusive(dir, what);
        }
        std::fs::create_dir_all(dir).map_err(|cause| LockError::Io {
            path: dir.into(),
            cause,
        })?;
        let folder = dir.join(LOCK_FILE);
        let mut f = open(&folder)?;
        try_take(&mut f, dir, &folder, true)?;
        // What an unsharded job that is refused reads (shards hold the folder together).
        stamp(&mut f, &format!("{what}, shards of a job of {n}"));
        let path = dir.join(format!(".nerfpp.shard-{k}-of-{n}.lock"));
        let mut s = open(&path)?;
        try_take(&mut s, dir, &path, false)?;
        stamp(&mut s, &format!("{what}, shard {k} of {n}"));
        Ok(Self { _files: vec![f, s] })
    }
}

/// The shards of jobs in `dir` that run now (their shard lock is held), as `(k, n)`, leaving
/// out `mine`. Asked under the folder's [`RecordLock`], which every shard holds while it takes
/// its shard lock, so that no shard is starting meanwhile (the probe takes each free lock for a
/// moment).
pub fn running_shards(dir: &Path, mine: (usize, usize)) -> Vec<(usize, usize)> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    let mut running = Vec::new();
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let Some((k, n)) = name
            .strip_prefix(".nerfpp.shard-")
            .and_then(|r| r.strip_suffix(".lock"))
            .and_then(|r| r.split_once("-of-"))
            .and_then(|(k, n)| Some((k.parse().ok()?, n.parse().ok()?)))
        else {
            continue;
        };
        if (k, n) == mine {
            continue;
        }
        let Ok(f) = crate::io::owned::open_rw(&e.path()) else {
            continue;
        };
        if matches!(f.try_lock(), Err(std::fs::TryLockError::WouldBlock)) {
            running.push((k, n));
        }
    }
    running.sort();
    running
}

/// A lock on one file of a folder, held only while a record in it is read and rewritten
/// (`frames.json` of a render folder that shards share): taken exclusively, waiting for the
/// other holder, which holds it for milliseconds.
#[derive(Debug)]
pub struct RecordLock {
    _file: File,
}

impl RecordLock {
    /// Waits for and takes `dir/NAME` (created if missing; the same checks as a folder lock).
    pub fn wait(dir: &Path, name: &str) -> Result<Self, LockError> {
        let path = dir.join(name);
        let f = open(&path)?;
        f.lock().map_err(|cause| LockError::Io { path, cause })?;
        Ok(Self { _file: f })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("nerfpp-lock-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn a_held_folder_is_refused_with_the_holders_pid_and_free_once_dropped() {
        let d = dir("ex");
        let a = FolderLock::exclusive(&d, "train").unwrap();
        let e = FolderLock::exclusive(&d, "train").unwrap_err().to_string();
        assert!(e.contains(&format!("pid {}", std::process::id())), "{e}");
        assert!(
            e.contains("nerfpp train") && e.contains(&d.display().to_string()),
            "{e}"
        );
        // Shards are refused while an unsharded job holds the folder.
        assert!(FolderLock::shard(&d, 0, 2, "render").is_err());
        drop(a);
        let _b = FolderLock::exclusive(&d, "render").unwrap();
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_lock_file_that_is_a_link_or_someone_elses_file_is_refused_and_left_alone() {
        let d = dir("foreign");
        std::fs::create_dir_all(&d).unwrap();
        let victim = d.join("notes.txt");
        std::fs::write(&victim, b"my notes").unwrap();
        #[cfg(unix)]
        {
            std::os::unix::fs::symlink(&victim, d.join(LOCK_FILE)).unwrap();
            let e = FolderLock::exclusive(&d, "train").unwrap_err().to_string();
            assert!(e.contains("symbolic link"), "{e}");
            std::fs::remove_file(d.join(LOCK_FILE)).unwrap();
        }
        std::fs::write(d.join(LOCK_FILE), b"someone's data").unwrap();
        let e = FolderLock::exclusive(&d, "train").unwrap_err().to_string();
        assert!(e.contains("not a nerfpp lock file"), "{e}");
        assert_eq!(std::fs::read(d.join(LOCK_FILE)).unwrap(), b"someone's data");
        assert_eq!(std::fs::read(&victim).unwrap(), b"my notes");
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn shards_share_a_folder_but_not_a_shard() {
        let d = dir("shard");
        let s0 = FolderLock::shard(&d, 0, 2, "render").unwrap();
        let _s1 = FolderLock::shard(&d, 1, 2, "render").unwrap();
        let e = FolderLock::shard(&d, 0, 2, "render")
            .unwrap_err()
            .to_string();
        assert!(e.contains("render, shard 0 of 2"), "{e}");
        assert!(FolderLock::exclusive(&d, "render").is_err());
        drop(s0);
        let _again = FolderLock::shard(&d, 0, 2, "render").unwrap();
        let _ = std::fs::remove_dir_all(&d);
    }
}
