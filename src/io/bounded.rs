//! Reading files nerfpp did not write (captures, camera paths, rays, checkpoints, records): every
//! read goes through [`open_regular`], which opens the file once without blocking, checks with
//! `fstat` that it is a regular file (a device such as `/dev/zero`, a FIFO, a socket or a link
//! to one is refused, never read and never waited on), and reads at most the limit the caller
//! states through a bounded `take` (a file that grows while it is read is refused too).

use std::fs::File;
use std::io::Read as _;
use std::path::Path;

/// The most bytes a text file (camera files, JSON, records) may have.
pub const MAX_TEXT_BYTES: u64 = 256 << 20;

/// The most bytes a binary file nerfpp reads whole (a model, an optimizer state, a COLMAP
/// `.bin`, an `.npy`) may have.
pub const MAX_BINARY_BYTES: u64 = 16 << 30;

fn not_regular(kind: &str) -> std::io::Error {
    std::io::Error::new(
        std::io::ErrorKind::InvalidInput,
        format!("not a regular file ({kind}); nerfpp reads only regular files"),
    )
}

fn too_large(len: u64, limit: u64) -> std::io::Error {
    std::io::Error::new(
        std::io::ErrorKind::FileTooLarge,
        format!("{len} bytes or more, over the limit of {limit} bytes for this file"),
    )
}

/// What kind of file the metadata describes, in words.
fn kind_of(m: &std::fs::Metadata) -> &'static str {
    let t = m.file_type();
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt as _;
        if t.is_char_device() || t.is_block_device() {
            return "a device";
        }
        if t.is_fifo() {
            return "a FIFO";
        }
        if t.is_socket() {
            return "a socket";
        }
    }
    if t.is_dir() {
        "a folder"
    } else {
        "not a file"
    }
}

/// Opens `path` for reading without waiting (a FIFO with no writer would block a plain open)
/// and returns it with its length, refusing anything that is not a regular file. A symbolic
/// link to a regular file is followed (captures are often linked in).
pub fn open_regular(path: &Path) -> std::io::Result<(File, u64)> {
    let mut o = std::fs::OpenOptions::new();
    o.read(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt as _;
        o.custom_flags(libc::O_NONBLOCK | libc::O_CLOEXEC | libc::O_NOCTTY);
    }
    let f = o.open(path)?;
    let m = f.metadata()?;
    if !m.is_file() {
        return Err(not_regular(kind_of(&m)));
    }
    Ok((f, m.len()))
}

/// Reads all of `path` (a regular file, at most `limit` bytes).
pub fn read(path: &Path, limit: u64) -> std::io::Result<Vec<u8>> {
    let (f, len) = open_regular(path)?;
    read_open(f, len, limit)
}

/// Reads all of an open file of `len` bytes (as its `fstat` said), at most `limit` bytes (a file
/// that grows while it is read is refused too).
pub fn read_open(f: File, len: u64, limit: u64) -> std::io::Result<Vec<u8>> {
    if len > limit {
        return Err(too_large(len, limit));
    }
    let mut bytes = Vec::with_capacity(len as usize);
    f.take(limit.saturating_add(1)).read_to_end(&mut bytes)?;
    if bytes.len() as u64 > limit {
        return Err(too_large(bytes.len() as u64, limit));
    }
    Ok(bytes)
}

/// `bytes` as UTF-8 text.
pub fn utf8(bytes: Vec<u8>) -> std::io::Result<String> {
    String::from_utf8(bytes)
        .map_err(|_| std::io::Error::new(std::io::ErrorKind::InvalidData, "not UTF-8 text"))
}

/// Reads all of `path` as UTF-8 text (a regular file, at most [`MAX_TEXT_BYTES`]).
pub fn read_text(path: &Path) -> std::io::Result<String> {
    utf8(read(path, MAX_TEXT_BYTES)?)
}

/// [`read_text`], `None` where the file does not exist.
pub fn read_text_if_exists(path: &Path) -> std::io::Result<Option<String>> {
    match read_text(path) {
        Ok(t) => Ok(Some(t)),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(e),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn devices_fifos_and_oversized_files_are_refused_without_reading() {
        let e = read(Path::new("/dev/zero"), 1 << 20).unwrap_err();
        assert!(e.to_string().contains("a device"), "{e}");
        let dir = std::env::temp_dir().join(format!("nerfpp-bounded-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        #[cfg(unix)]
        {
            let link = dir.join("zero.txt");
            std::os::unix::fs::symlink("/dev/zero", &link).unwrap();
            assert!(read_text(&link)
                .unwrap_err()
                .to_string()
                .contains("a device"));
            let fifo = dir.join("fifo.txt");
            let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
            // SAFETY: a valid NUL-terminated path; mkfifo only creates a file.
            assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
            // No writer: a plain open would block forever.
            assert!(read_text(&fifo).unwrap_err().to_string().contains("a FIFO"));
        }
        let big = dir.join("big.bin");
        std::fs::write(&big, vec![7u8; 100]).unwrap();
        assert_eq!(read(&big, 100).unwrap().len(), 100);
        assert_eq!(
            read(&big, 99).unwrap_err().kind(),
            std::io::ErrorKind::FileTooLarge
        );
        assert!(read_text(&dir).unwrap_err().to_string().contains("folder"));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
