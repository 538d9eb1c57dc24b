//! A checkpoint's optimizer file (`optim_NNNNNNNN.safetensors`) as resume reads it: the Adam
//! moments and step, the run's training clock and the occupancy grid, from one read of the file.

use std::path::Path;

use super::opt_err;
use crate::nerf::occupancy::Occupancy;
use crate::nerf::RenderError;

/// An optimizer file read once: its bytes and metadata. Every error names the file.
pub(super) struct OptimFile<'p> {
    path: &'p Path,
    bytes: Vec<u8>,
    meta: std::collections::HashMap<String, String>,
}

impl<'p> OptimFile<'p> {
    pub(super) fn read(path: &'p Path) -> Result<Self, RenderError> {
        let bytes = crate::io::bounded::read(path, crate::io::bounded::MAX_BINARY_BYTES)
            .map_err(|e| opt_err(path, e))?;
        let (_, meta) =
            safetensors::SafeTensors::read_metadata(&bytes).map_err(|e| opt_err(path, e))?;
        let meta = meta.metadata().clone().unwrap_or_default();
        Ok(Self { path, bytes, meta })
    }

    fn bad(&self, why: impl std::fmt::Display) -> RenderError {
        opt_err(self.path, why)
    }

    fn tensors(&self) -> Result<safetensors::SafeTensors<'_>, RenderError> {
        safetensors::SafeTensors::deserialize(&self.bytes).map_err(|e| self.bad(e))
    }
}

impl OptimFile<'_> {
    /// The Adam moments and step: (m, v, step).
    pub(super) fn moments(&self) -> Result<(Vec<[f32; 4]>, Vec<[f32; 4]>, u32), RenderError> {
        let f = self;
        let st = f.tensors()?;
        let step: u32 = f
            .meta
            .get("step")
            .and_then(|s| s.parse().ok())
            .ok_or_else(|| f.bad("metadata `step` missing"))?;
        let get = |name: &str| -> Result<Vec<[f32; 4]>, RenderError> {
            let t = st
                .tensor(name)
                .map_err(|e| f.bad(format!("`{name}`: {e}")))?;
            Ok(bytemuck::pod_collect_to_vec(t.data()))
        };
        Ok((get("adam_m")?, get("adam_v")?, step))
    }

    /// The training clock the file records (`train_seconds`; 0 where it has none).
    pub(super) fn clock(&self) -> Result<f64, RenderError> {
        let f = self;
        match f.meta.get("train_seconds") {
            None => Ok(0.0),
            Some(v) => v
                .parse::<f64>()
                .ok()
                .filter(|t| t.is_finite() && *t >= 0.0)
                .ok_or_else(|| {
                    f.bad(format!(
                        "`train_seconds` = `{v}` is not a number of seconds ≥ 0"
                    ))
                }),
        }
    }

    /// The occupancy grid the file holds (None: the run had none yet).
    pub(super) fn grid(&self) -> Result<Option<Occupancy>, RenderError> {
        let f = self;
        let st = f.tensors()?;
        let meta = &f.meta;
        let Some(res) = meta.get("grid_res") else {
            return Ok(None);
        };
        let bad = |why: String| f.bad(format!("occupancy grid: {why}"));
        let res: u32 = res
            .parse()
            .ok()
            .filter(|r| crate::nerf::occupancy::GRID_RES.contains(r))
            .ok_or_else(|| {
                bad(format!(
                    "resolution `{res}` outside {:?}",
                    crate::nerf::occupancy::GRID_RES
                ))
            })?;
        let sigma = |k: &str| -> Result<f32, RenderError> {
            meta.get(k)
                .and_then(|v| v.parse::<f32>().ok())
                .filter(|v| v.is_finite() && *v > 0.0)
                .ok_or_else(|| bad(format!("`{k}` missing or not a positive number")))
        };
        let sigma_below = [sigma("grid_sigma_fg")?, sigma("grid_sigma_bg")?];
        let words = |name: &str, per_level: usize| -> Result<Vec<Vec<u32>>, RenderError> {
            let t = st.tensor(name).map_err(|e| bad(format!("`{name}`: {e}")))?;
            let shape = t.shape();
            if t.dtype() != safetensors::Dtype::U32 || shape.len() != 2 || shape[1] != per_level {
                return Err(bad(format!(
                    "`{name}` is {:?} {shape:?}, expected u32 [levels, {per_level}]",
                    t.dtype()
                )));
            }
            let all: Vec<u32> = bytemuck::pod_collect_to_vec(t.data());
            Ok(all.chunks(per_level).map(|c| c.to_vec()).collect())
        };
        let bg_res = crate::nerf::occupancy::bg_res_for(res);
        Ok(Some(Occupancy {
            res,
            sigma_below,
            levels: words("grid_fg", Occupancy::words_per_level(res))?,
            bg_levels: words("grid_bg", Occupancy::bg_words_per_level(bg_res))?,
        }))
    }
}

/// Loads the optimizer state of a run; returns (m, v, step).
pub fn load_optimizer(path: &Path) -> Result<(Vec<[f32; 4]>, Vec<[f32; 4]>, u32), RenderError> {
    OptimFile::read(path)?.moments()
}

/// The training clock an optimizer file records (`train_seconds`; 0 where it has none).
pub fn optimizer_clock(path: &Path) -> Result<f64, RenderError> {
    OptimFile::read(path)?.clock()
}

/// Reads the occupancy grid a checkpoint's optimizer file holds (None: the run had none yet).
pub fn load_grid(path: &Path) -> Result<Option<Occupancy>, RenderError> {
    OptimFile::read(path)?.grid()
}
