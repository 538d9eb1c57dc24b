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

fn open(path: &Path) -> Result<File, LockError> {
    std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .open(path)
        .map_err(|cause| LockError::Io {
            path: path.into(),
            cause,
        })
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
