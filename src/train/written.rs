//! `checkpoints/written.json`: the checkpoint files a run wrote and has not removed, each
//! recorded before it is written. A run removes only files named here, so a killed write's
//! files go at the next checkpoint and a file the run did not write (a user's, another run's)
//! is never removed.

use std::path::Path;

use super::opt_err;
use crate::nerf::RenderError;

/// Whether `name` is a checkpoint file nerfpp writes: `model_STEP.safetensors` or
/// `optim_STEP.safetensors`, STEP eight digits.
pub(super) fn is_checkpoint_name(name: &str) -> bool {
    ["model_", "optim_"].iter().any(|p| {
        name.strip_prefix(p)
            .and_then(|r| r.strip_suffix(".safetensors"))
            .is_some_and(|d| d.len() == 8 && d.bytes().all(|b| b.is_ascii_digit()))
    })
}

/// The file name of a manifest entry `checkpoints/NAME` where NAME is a checkpoint file name.
pub(super) fn file_name_in(rel: &str) -> Option<String> {
    let name = rel.strip_prefix("checkpoints/")?;
    is_checkpoint_name(name).then(|| name.to_string())
}

/// The checkpoint files recorded in `record`: plain checkpoint names only; anything else in
/// the record is ignored, never made a path.
pub(super) fn read(record: &Path) -> Vec<String> {
    let Ok(Some(text)) = crate::io::bounded::read_text_if_exists(record) else {
        return Vec::new();
    };
    let names: Vec<String> = serde_json::from_str(&text).unwrap_or_else(|_| {
        log::warn!(
            "{}: not a list of checkpoint files; nothing it names is removed",
            record.display()
        );
        Vec::new()
    });
    names
        .into_iter()
        .filter(|n| is_checkpoint_name(n))
        .collect()
}

/// Writes the record (atomically).
pub(super) fn write(record: &Path, names: &[String]) -> Result<(), RenderError> {
    let text = serde_json::to_string_pretty(names).expect("names serialise");
    crate::io::write_atomic(record, text.as_bytes()).map_err(|e| opt_err(record, e))
}

/// Removes from `dir` the files `record` names that are not in `keep` (regular files only,
/// never through a link), and keeps the record of what is left.
pub(super) fn remove_unkept(dir: &Path, record: &Path, keep: &[String]) {
    let mut left = Vec::new();
    for name in read(record) {
        if keep.contains(&name) {
            left.push(name);
            continue;
        }
        let p = dir.join(&name);
        let regular = std::fs::symlink_metadata(&p).is_ok_and(|m| m.file_type().is_file());
        if regular && std::fs::remove_file(&p).is_err() {
            left.push(name);
        }
    }
    let _ = write(record, &left);
}
