//! Reading a model file of either kind: nerfpp's safetensors ([`super::weights`]) or a
//! checkpoint of the official code ([`super::pth`]). The one place that knows both, so that
//! neither reader depends on the other.

use std::path::Path;

use super::weights::{Model, ModelError};

impl Model {
    /// Reads a model file: a nerfpp safetensors file, or a checkpoint of the official code (`.pth`, read by
    /// [`crate::model::pth`] with the `args.txt` beside it), told apart by their first bytes.
    pub fn load(path: &Path) -> Result<Self, ModelError> {
        let io = |cause| ModelError::Io {
            path: path.into(),
            cause,
        };
        let mut head = [0u8; 9];
        let n = {
            use std::io::Read as _;
            let mut f = std::fs::File::open(path).map_err(io)?;
            let mut n = 0;
            while n < head.len() {
                match f.read(&mut head[n..]).map_err(io)? {
                    0 => break,
                    k => n += k,
                }
            }
            n
        };
        if !super::pth::looks_like_safetensors(&head[..n]) {
            let ckpt = super::pth::read(path, None)?;
            for w in &ckpt.warnings {
                log::warn!("{w}");
            }
            return Ok(ckpt.model);
        }
        let bytes = std::fs::read(path).map_err(io)?;
        Self::from_bytes(&bytes, path)
    }
}
