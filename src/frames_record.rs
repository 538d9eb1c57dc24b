//! `frames.json`: what a render folder's frames were made from, frame by frame. The record
//! holds the job's key (the model file's SHA-256, taken from the bytes that were parsed, and that
//! of every setting that changes a pixel), its shard count, every frame of the path in order,
//! and the frames finished under that key with the outputs written. A frame counts as finished
//! only once it is recorded there, after its files are in place; so a forced render with another
//! model that stops half-way (a killed job, one shard of two) leaves the old frames unrecorded,
//! and a later render renders them again rather than keeping them, and `nerfpp video` takes the
//! recorded frames of the path only.
//!
//! Shards of one job share the record: each reads and rewrites it under the folder's record lock
//! (`.nerfpp.frames.lock`, held for milliseconds), and takes its shard lock under it too, so a
//! job with another key or another shard count is refused while shards of the other run, naming
//! both.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::lock::{FolderLock, LockError, RecordLock};

/// The file the record lives in.
pub const FRAMES_RECORD: &str = "frames.json";
/// The lock held while the record is read and rewritten.
pub const RECORD_LOCK: &str = ".nerfpp.frames.lock";

/// What a job's frames are made from.
#[derive(serde::Serialize, serde::Deserialize, Clone, PartialEq, Eq, Debug)]
pub struct FramesKey {
    /// The model file as the user named it (for messages).
    pub model: String,
    pub model_sha256: String,
    pub settings_sha256: String,
}

#[derive(serde::Serialize, serde::Deserialize, Debug)]
struct Record {
    #[serde(flatten)]
    key: FramesKey,
    /// The shard count of the job writing the folder (1: unsharded).
    #[serde(default = "one")]
    shards: usize,
    /// Every frame of the path, in order.
    #[serde(default)]
    frames: Vec<String>,
    /// The frames finished under this key, each with the outputs written.
    #[serde(default)]
    done: BTreeMap<String, Vec<String>>,
}

fn one() -> usize {
    1
}

#[derive(Debug, thiserror::Error)]
pub enum FramesError {
    #[error(transparent)]
    Lock(#[from] LockError),
    #[error("{path}: {why}")]
    File { path: PathBuf, why: String },
    #[error("{dir}: the frames there {why}")]
    OtherKey { dir: PathBuf, why: String },
    #[error("{dir}: {running} of a job with {theirs} is rendering into this folder; this job has {ours}. Shards of one folder must be one job (the same model, settings and shard count): wait for it, or render into another folder")]
    OtherJob {
        dir: PathBuf,
        running: String,
        theirs: String,
        ours: String,
    },
    #[error("{dir}: another job (model {model}) took this folder while this one ran (a forced render); this job's frames are no longer recorded: render into another folder")]
    Taken { dir: PathBuf, model: String },
}

/// A job's hold on a render folder: its folder lock and the record's key.
#[derive(Debug)]
pub struct FramesRecord {
    dir: PathBuf,
    key: FramesKey,
    finished: BTreeMap<String, Vec<String>>,
    _lock: FolderLock,
}

fn read_record(dir: &Path) -> Result<Option<Record>, FramesError> {
    let path = dir.join(FRAMES_RECORD);
    let text = crate::io::bounded::read_text_if_exists(&path).map_err(|e| FramesError::File {
        path: path.clone(),
        why: format!("cannot read: {e}"),
    })?;
    text.map(|t| {
        serde_json::from_str(&t).map_err(|e| FramesError::File {
            path: path.clone(),
            why: format!("not a frames record: {e}"),
        })
    })
    .transpose()
}

/// Rewrites the record; the caller holds the record lock. Every writer of the record holds it,
/// so a temporary file of the record found here is one a killed writer left: it goes.
fn write_record(dir: &Path, r: &Record) -> Result<(), FramesError> {
    let path = dir.join(FRAMES_RECORD);
    crate::io::remove_temp_files_of(&path);
    let text = serde_json::to_string_pretty(r).expect("the record serialises");
    crate::io::write_atomic(&path, text.as_bytes()).map_err(|e| FramesError::File {
        path,
        why: format!("cannot write: {e}"),
    })
}

fn job_words(key: &FramesKey, shards: usize) -> String {
    format!(
        "model {} (SHA-256 {}), settings {}, {shards} shard{}",
        key.model,
        &key.model_sha256[..key.model_sha256.len().min(12)],
        &key.settings_sha256[..key.settings_sha256.len().min(12)],
        if shards == 1 { "" } else { "s" }
    )
}

impl FramesRecord {
    /// Takes `dir` for shard `k` of `n` of the job with `key` (its frames `names`, in path
    /// order) and brings the record up to date: a folder recorded under another key is refused
    /// unless `force` (then its record starts anew, no frame finished), as is a folder holding
    /// frames with no record; a job with another key or shard count is refused while any of its
    /// shards runs. `frame_files(name)` are the files a frame of this job writes.
    pub fn begin(
        dir: &Path,
        key: FramesKey,
        names: &[String],
        (k, n): (usize, usize),
        force: bool,
        frame_files: &dyn Fn(&str) -> Vec<PathBuf>,
    ) -> Result<Self, FramesError> {
        std::fs::create_dir_all(dir).map_err(|e| FramesError::File {
            path: dir.into(),
            why: format!("cannot create: {e}"),
        })?;
        let record_lock = RecordLock::wait(dir, RECORD_LOCK)?;
        let lock = FolderLock::shard(dir, k, n, "render")?;
        let old = read_record(dir)?;
        let running = crate::lock::running_shards(dir, (k, n));
        let fresh = || Record {
            key: key.clone(),
            shards: n,
            frames: names.to_vec(),
            done: BTreeMap::new(),
        };
        let record = match old {
            Some(o) if o.key == key => {
                let other_count: Vec<_> = running.iter().filter(|(_, m)| *m != n).collect();
                if let Some(&&(rk, rn)) = other_count.first() {
                    return Err(FramesError::OtherJob {
                        dir: dir.into(),
                        running: format!("shard {rk}/{rn}"),
                        theirs: job_words(&o.key, o.shards.max(rn)),
                        ours: job_words(&key, n),
                    });
                }
                Record {
                    shards: n,
                    frames: names.to_vec(),
                    ..o
                }
            }
            Some(o) => {
                if let Some(&(rk, rn)) = running.first() {
                    return Err(FramesError::OtherJob {
                        dir: dir.into(),
                        running: format!("shard {rk}/{rn}"),
                        theirs: job_words(&o.key, o.shards),
                        ours: job_words(&key, n),
                    });
                }
                if !force {
                    let why = if o.key.model_sha256 != key.model_sha256 {
                        format!(
                            "were rendered from another model ({}, SHA-256 {})",
                            o.key.model, o.key.model_sha256
                        )
                    } else {
                        "were rendered with other settings (sample counts, approximations, numeric mode, MLP path, near bound or cameras)".to_string()
                    };
                    return Err(FramesError::OtherKey {
                        dir: dir.into(),
                        why,
                    });
                }
                fresh()
            }
            None => {
                let any = names
                    .iter()
                    .flat_map(|v| frame_files(v))
                    .any(|p| p.is_file());
                if any && !force {
                    return Err(FramesError::OtherKey {
                        dir: dir.into(),
                        why: format!("have no record ({FRAMES_RECORD}) of the model and settings they came from"),
                    });
                }
                fresh()
            }
        };
        write_record(dir, &record)?;
        drop(record_lock);
        Ok(Self {
            dir: dir.into(),
            key,
            finished: record.done,
            _lock: lock,
        })
    }

    /// Whether frame `name` was finished under this job's key with every one of `outputs`
    /// (as recorded when the job began; its files are checked by the caller).
    pub fn is_finished(&self, name: &str, outputs: &[String]) -> bool {
        self.finished
            .get(name)
            .is_some_and(|done| outputs.iter().all(|o| done.contains(o)))
    }

    /// Records frame `name` as finished with `outputs` (its files are in place).
    pub fn finish(&self, name: &str, outputs: &[String]) -> Result<(), FramesError> {
        let _l = RecordLock::wait(&self.dir, RECORD_LOCK)?;
        let mut r = read_record(&self.dir)?.ok_or_else(|| FramesError::File {
            path: self.dir.join(FRAMES_RECORD),
            why: "removed while the job ran".into(),
        })?;
        if r.key != self.key {
            return Err(FramesError::Taken {
                dir: self.dir.clone(),
                model: r.key.model,
            });
        }
        let done = r.done.entry(name.to_string()).or_default();
        for o in outputs {
            if !done.contains(o) {
                done.push(o.clone());
            }
        }
        done.sort();
        write_record(&self.dir, &r)
    }
}

/// The frames of a render folder as its record has them: every frame of the path in order, and
/// which of them are finished with a colour image (`rgb`).
pub fn recorded_frames(dir: &Path) -> Result<(Vec<String>, Vec<bool>), FramesError> {
    let r = read_record(dir)?.ok_or_else(|| FramesError::File {
        path: dir.join(FRAMES_RECORD),
        why: "missing: not a render folder of nerfpp (a camera path's render writes it), so which PNGs are the job's frames is not known".into(),
    })?;
    // A name read from the record becomes a path only as a plain file stem.
    for f in &r.frames {
        crate::scene::names::check(f, &dir.join(FRAMES_RECORD)).map_err(|e| FramesError::File {
            path: dir.join(FRAMES_RECORD),
            why: e.to_string(),
        })?;
    }
    let done = r
        .frames
        .iter()
        .map(|f| r.done.get(f).is_some_and(|o| o.iter().any(|x| x == "rgb")))
        .collect();
    Ok((r.frames, done))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_killed_writers_temporary_record_is_removed_by_the_next_writer() {
        let dir = std::env::temp_dir().join(format!("nerfpp-frames-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let key = FramesKey {
            model: "m".into(),
            model_sha256: "a".repeat(64),
            settings_sha256: "b".repeat(64),
        };
        let names = vec!["00000".to_string()];
        let none = |_: &str| Vec::new();
        drop(FramesRecord::begin(&dir, key.clone(), &names, (0, 1), false, &none).unwrap());
        // What a kill -9 in the middle of write_atomic leaves.
        let left = crate::io::temp_name(&dir.join(FRAMES_RECORD));
        std::fs::write(&left, b"{ half a record").unwrap();
        let job = FramesRecord::begin(&dir, key, &names, (0, 1), false, &none).unwrap();
        assert!(!left.exists(), "{} left in place", left.display());
        job.finish("00000", &["rgb".to_string()]).unwrap();
        assert_eq!(recorded_frames(&dir).unwrap(), (names, vec![true]));
        drop(job);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
