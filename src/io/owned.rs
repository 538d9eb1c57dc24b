//! Files nerfpp writes in place rather than by rename (lock files, the training log
//! `metrics.jsonl`) and folders it creates inside an output folder (`checkpoints/`, a split's
//! `rgb/`): opened or created without following a symbolic link (`O_NOFOLLOW`), and refused
//! unless they are a regular file (or folder) with no other name (`st_nlink` 1: a hard link to
//! someone else's file is not ours to write). A file refused here is left as it is.

use std::fs::File;
use std::path::Path;

fn refuse(why: String) -> std::io::Error {
    std::io::Error::new(std::io::ErrorKind::InvalidInput, why)
}

/// Checks that an opened file is nerfpp's to write: a regular file with one name; its length.
fn check_own(f: &File) -> std::io::Result<u64> {
    let m = f.metadata()?;
    if !m.is_file() {
        return Err(refuse(
            "not a regular file; nerfpp writes only its own regular files".into(),
        ));
    }
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt as _;
        if m.nlink() != 1 {
            return Err(refuse(format!(
                "has {} names (a hard link to another file); nerfpp writes only files it created",
                m.nlink()
            )));
        }
    }
    Ok(m.len())
}

fn link_error(e: std::io::Error) -> std::io::Error {
    #[cfg(unix)]
    if e.raw_os_error() == Some(libc::ELOOP) {
        return refuse(
            "is a symbolic link; nerfpp never writes through a link it did not make".into(),
        );
    }
    e
}

fn options() -> std::fs::OpenOptions {
    let mut o = std::fs::OpenOptions::new();
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt as _;
        o.custom_flags(libc::O_NOFOLLOW | libc::O_CLOEXEC | libc::O_NONBLOCK);
    }
    o
}

/// Opens (creating it if missing) a file nerfpp keeps and rewrites in place, such as a lock
/// file, for reading and writing; never truncates it here.
pub fn open_rw(path: &Path) -> std::io::Result<File> {
    let f = options()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .open(path)
        .map_err(link_error)?;
    check_own(&f)?;
    Ok(f)
}

/// Opens (creating it if missing) a log nerfpp appends to.
pub fn open_append(path: &Path) -> std::io::Result<File> {
    let f = options()
        .append(true)
        .create(true)
        .open(path)
        .map_err(link_error)?;
    check_own(&f)?;
    Ok(f)
}

/// Reads a text file nerfpp keeps in place (the training log) for rewriting it: `None` where it
/// does not exist; refused where it is a link, not a regular file or a file with another name
/// (what nerfpp then writes there would replace someone's file), and bounded.
pub fn read_own_text(path: &Path) -> std::io::Result<Option<String>> {
    let f = match options().read(true).open(path) {
        Ok(f) => f,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(link_error(e)),
    };
    let len = check_own(&f)?;
    let bytes = super::bounded::read_open(f, len, super::bounded::MAX_TEXT_BYTES)?;
    super::bounded::utf8(bytes).map(Some)
}

/// Creates the folder `dir` (and its parents) if missing, refusing a `dir` that is a symbolic
/// link or not a folder: what nerfpp then writes inside stays inside the output folder.
pub fn create_dir(dir: &Path) -> std::io::Result<()> {
    match std::fs::symlink_metadata(dir) {
        Ok(m) if m.file_type().is_symlink() => Err(refuse(
            "is a symbolic link; nerfpp writes its files only into folders it can vouch for (remove the link)".into(),
        )),
        Ok(m) if !m.is_dir() => Err(refuse("exists and is not a folder".into())),
        Ok(_) => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => std::fs::create_dir_all(dir),
        Err(e) => Err(e),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn links_hard_links_and_non_files_are_refused_and_left_alone() {
        let dir = std::env::temp_dir().join(format!("nerfpp-owned-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let victim = dir.join("victim.txt");
        std::fs::write(&victim, b"precious").unwrap();
        #[cfg(unix)]
        {
            let link = dir.join("link.lock");
            std::os::unix::fs::symlink(&victim, &link).unwrap();
            assert!(open_rw(&link)
                .unwrap_err()
                .to_string()
                .contains("symbolic link"));
            assert!(open_append(&link).is_err());
            let hard = dir.join("hard.lock");
            std::fs::hard_link(&victim, &hard).unwrap();
            assert!(open_rw(&hard)
                .unwrap_err()
                .to_string()
                .contains("hard link"));
            let ldir = dir.join("linked_dir");
            std::os::unix::fs::symlink(&dir, &ldir).unwrap();
            assert!(create_dir(&ldir).is_err());
        }
        assert_eq!(std::fs::read(&victim).unwrap(), b"precious");
        assert!(open_rw(&dir).is_err(), "a folder is not a file");
        let mine = dir.join("mine.lock");
        open_rw(&mine).unwrap();
        open_append(&dir.join("log.jsonl")).unwrap();
        create_dir(&dir.join("a/b")).unwrap();
        let _ = std::fs::remove_dir_all(&dir);
    }
}
