//! Reading a model file of either kind: nerfpp's safetensors ([`super::weights`]) or a
//! checkpoint of the official code ([`super::pth`]). The one place that knows both, so that
//! neither reader depends on the other.

use std::path::Path;

use super::weights::{Model, ModelError};

/// Lower-case hex of `bytes` (the SHA-256s nerfpp records).
pub fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// A model file as read: the model and the SHA-256 of the bytes it was parsed from (what a
/// render folder's frames record says they came from).
pub struct LoadedModel {
    pub model: Model,
    pub sha256: String,
}

impl Model {
    /// Reads a model file: a nerfpp safetensors file, or a checkpoint of the official code (`.pth`, read by
    /// [`crate::model::pth`] with the `args.txt` beside it), told apart by their first bytes.
    pub fn load(path: &Path) -> Result<Self, ModelError> {
        Self::load_hashed(path).map(|l| l.model)
    }

    /// [`Model::load`] with the SHA-256 of the very bytes parsed: the file is opened once (a
    /// regular file, bounded), a safetensors file read into memory, hashed and parsed from that
    /// copy; a checkpoint of torch hashed through the open file and parsed through the same open
    /// file (`/proc/self/fd`), so a file replaced meanwhile is never the one hashed.
    pub fn load_hashed(path: &Path) -> Result<LoadedModel, ModelError> {
        use sha2::Digest as _;
        use std::io::{Read as _, Seek as _};
        let io = |cause| ModelError::Io {
            path: path.into(),
            cause,
        };
        let (mut f, len) = crate::io::bounded::open_regular(path).map_err(io)?;
        let limit = crate::io::bounded::MAX_BINARY_BYTES.min(super::pth::MAX_PTH_BYTES);
        let mut head = [0u8; 9];
        let mut n = 0;
        while n < head.len() {
            match f.read(&mut head[n..]).map_err(io)? {
                0 => break,
                k => n += k,
            }
        }
        f.rewind().map_err(io)?;
        if super::pth::looks_like_safetensors(&head[..n]) {
            let bytes = crate::io::bounded::read_open(f, len, limit).map_err(io)?;
            let sha256 = hex(&sha2::Sha256::digest(&bytes));
            let model = Self::from_bytes(&bytes, path)?;
            return Ok(LoadedModel { model, sha256 });
        }
        if len > limit {
            return Err(io(std::io::Error::new(
                std::io::ErrorKind::FileTooLarge,
                format!("{len} bytes: larger than any model nerfpp reads ({limit} bytes)"),
            )));
        }
        let mut h = sha2::Sha256::new();
        std::io::copy(&mut (&mut f).take(limit + 1), &mut h).map_err(io)?;
        let sha256 = hex(&h.finalize());
        // The checkpoint reader opens by path: the open file's own name, where the system has
        // one, so that the bytes parsed are the bytes hashed.
        #[cfg(target_os = "linux")]
        let through = {
            use std::os::fd::AsRawFd as _;
            std::path::PathBuf::from(format!("/proc/self/fd/{}", f.as_raw_fd()))
        };
        #[cfg(not(target_os = "linux"))]
        let through = path.to_path_buf();
        let through = if through.exists() {
            through
        } else {
            path.to_path_buf()
        };
        let ckpt = super::pth::read_as(&through, path, None)?;
        drop(f);
        for w in &ckpt.warnings {
            log::warn!("{w}");
        }
        Ok(LoadedModel {
            model: ckpt.model,
            sha256,
        })
    }
}
