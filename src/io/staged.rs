//! An output folder written whole (`synth`, `import`, `path`): never merged into what a folder
//! already holds. A destination that exists and is not empty is refused unless the caller
//! overwrites; the command then writes into a fresh hidden folder beside it and
//! [`StagedDir::commit`] swaps it into place (rename the old folder aside, rename the new one in,
//! remove the old), so a killed command leaves the old folder or the new one, never a mixture,
//! and a second command's files never stand beside the first's.

use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum StagedError {
    #[error("{0}: the folder is not empty, and nothing is merged into older output")]
    NotEmpty(PathBuf),
    #[error(
        "{0}: exists and is not a folder (a file, or a symbolic link: name the folder itself)"
    )]
    NotAFolder(PathBuf),
    #[error("{0}: {1}")]
    Io(PathBuf, std::io::Error),
}

/// A folder being written, to be put in place of `dest` by [`StagedDir::commit`]; removed if
/// dropped before.
#[derive(Debug)]
pub struct StagedDir {
    dest: PathBuf,
    work: PathBuf,
    done: bool,
}

/// Whether `dir` is missing or an empty folder.
fn is_empty_or_missing(dir: &Path) -> Result<bool, StagedError> {
    match std::fs::symlink_metadata(dir) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(true),
        Err(e) => Err(StagedError::Io(dir.into(), e)),
        Ok(m) if m.is_dir() => Ok(std::fs::read_dir(dir)
            .map_err(|e| StagedError::Io(dir.into(), e))?
            .next()
            .is_none()),
        Ok(_) => Err(StagedError::NotAFolder(dir.into())),
    }
}

/// `.NAME.PURPOSE-PID-R` beside `dest`.
fn sibling(dest: &Path, purpose: &str) -> PathBuf {
    let name = dest
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "out".into());
    super::parent_of(dest).join(format!(
        ".{name}.{purpose}-{}-{}",
        std::process::id(),
        super::unpredictable()
    ))
}

impl StagedDir {
    /// Starts writing `dest`: refused where it exists and is not empty, unless `overwrite`.
    pub fn begin(dest: &Path, overwrite: bool) -> Result<Self, StagedError> {
        if dest.file_name().is_none() {
            return Err(StagedError::NotAFolder(dest.into()));
        }
        if !overwrite && !is_empty_or_missing(dest)? {
            return Err(StagedError::NotEmpty(dest.into()));
        }
        if let Ok(m) = std::fs::symlink_metadata(dest) {
            if !m.is_dir() {
                return Err(StagedError::NotAFolder(dest.into()));
            }
        }
        let parent = super::parent_of(dest);
        std::fs::create_dir_all(parent).map_err(|e| StagedError::Io(parent.into(), e))?;
        let work = sibling(dest, "staged");
        std::fs::create_dir(&work).map_err(|e| StagedError::Io(work.clone(), e))?;
        Ok(Self {
            dest: dest.into(),
            work,
            done: false,
        })
    }

    /// Where the command writes (a hidden folder beside the destination).
    pub fn path(&self) -> &Path {
        &self.work
    }

    /// The destination.
    pub fn dest(&self) -> &Path {
        &self.dest
    }

    /// Puts the written folder in place of the destination (whose old content, if any, is
    /// removed once the new folder is in place).
    pub fn commit(mut self) -> Result<(), StagedError> {
        let old = sibling(&self.dest, "replaced");
        let had_old = match std::fs::symlink_metadata(&self.dest) {
            Ok(_) => {
                std::fs::rename(&self.dest, &old)
                    .map_err(|e| StagedError::Io(self.dest.clone(), e))?;
                true
            }
            Err(_) => false,
        };
        if let Err(e) = std::fs::rename(&self.work, &self.dest) {
            if had_old {
                let _ = std::fs::rename(&old, &self.dest);
            }
            return Err(StagedError::Io(self.dest.clone(), e));
        }
        self.done = true;
        super::sync_dir(&self.dest).map_err(|e| StagedError::Io(self.dest.clone(), e))?;
        if had_old {
            // A link in the old folder is removed as a link, never followed.
            let _ = std::fs::remove_dir_all(&old);
        }
        Ok(())
    }
}

impl Drop for StagedDir {
    fn drop(&mut self) {
        if !self.done {
            let _ = std::fs::remove_dir_all(&self.work);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_non_empty_destination_is_refused_and_replaced_whole_with_overwrite() {
        let root = std::env::temp_dir().join(format!("nerfpp-staged-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        std::fs::create_dir_all(&root).unwrap();
        let dest = root.join("out");
        let s = StagedDir::begin(&dest, false).unwrap();
        std::fs::write(s.path().join("a"), b"1").unwrap();
        s.commit().unwrap();
        assert!(matches!(
            StagedDir::begin(&dest, false),
            Err(StagedError::NotEmpty(_))
        ));
        let s = StagedDir::begin(&dest, true).unwrap();
        std::fs::write(s.path().join("b"), b"2").unwrap();
        // Dropped without commit: the old folder stands, the staged one is gone.
        drop(s);
        assert!(dest.join("a").is_file());
        let s = StagedDir::begin(&dest, true).unwrap();
        std::fs::write(s.path().join("b"), b"2").unwrap();
        s.commit().unwrap();
        assert!(
            !dest.join("a").exists(),
            "nothing of the old folder is kept"
        );
        assert!(dest.join("b").is_file());
        assert_eq!(
            std::fs::read_dir(&root).unwrap().count(),
            1,
            "no folder left beside it"
        );
        std::fs::write(root.join("file"), b"x").unwrap();
        assert!(StagedDir::begin(&root.join("file"), true).is_err());
        let _ = std::fs::remove_dir_all(&root);
    }
}
