//! Capture readers, one module per format, each returning the same [`Dataset`]:
//! NeRF++ layout ([`nerfpp`], also the writer), `cam_dict_norm.json` ([`camdict`]), Blender /
//! instant-ngp `transforms*.json` ([`blender`]), LLFF `poses_bounds.npy` ([`llff`]) and COLMAP
//! sparse models, text and binary ([`colmap`]).

use std::path::{Path, PathBuf};

pub use super::dataset::Distortion;
use super::dataset::{invalid, Dataset, DatasetError};

pub mod blender;
pub mod camdict;
pub mod colmap;
pub mod llff;
pub mod nerfpp;

/// Capture formats `nerfpp import` reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    Auto,
    Nerfpp,
    Camdict,
    Blender,
    Llff,
    Colmap,
}

/// Options common to the readers.
#[derive(Clone, Debug)]
pub struct ReadOptions {
    /// Integer downscale factor applied to intrinsics (images are resampled when written).
    pub downscale: usize,
    /// Background colour RGBA images are composited on.
    pub background: [f32; 3],
}

impl Default for ReadOptions {
    fn default() -> Self {
        Self {
            downscale: 1,
            background: [1.0, 1.0, 1.0],
        }
    }
}

/// Guesses the format of `src` from the files it holds.
pub fn detect(src: &Path) -> Result<Format, DatasetError> {
    let has = |p: &str| src.join(p).exists();
    if src.is_file() {
        let name = src
            .file_name()
            .map(|n| n.to_string_lossy().to_string())
            .unwrap_or_default();
        if name.starts_with("transforms") {
            return Ok(Format::Blender);
        }
        if name.ends_with(".json") {
            return Ok(Format::Camdict);
        }
        if name == "poses_bounds.npy" {
            return Ok(Format::Llff);
        }
    }
    if has("train/pose") || has("test/pose") || has("camera_path/pose") {
        Ok(Format::Nerfpp)
    } else if has("transforms.json") || has("transforms_train.json") {
        Ok(Format::Blender)
    } else if has("poses_bounds.npy") {
        Ok(Format::Llff)
    } else if has("cam_dict_norm.json") {
        Ok(Format::Camdict)
    } else if has("cameras.txt")
        || has("cameras.bin")
        || has("sparse/0/cameras.txt")
        || has("sparse/0/cameras.bin")
    {
        Ok(Format::Colmap)
    } else {
        Err(super::dataset::DatasetError::UnknownFormat { path: src.into() })
    }
}

/// Reads `src` in `format` (detected when `Auto`).
pub fn read(src: &Path, format: Format, opts: &ReadOptions) -> Result<Dataset, DatasetError> {
    let format = if format == Format::Auto {
        detect(src)?
    } else {
        format
    };
    let mut ds = match format {
        Format::Auto => unreachable!("resolved above"),
        Format::Nerfpp => nerfpp::read(src, opts)?,
        Format::Camdict => camdict::read(src, opts)?,
        Format::Blender => blender::read(src, opts)?,
        Format::Llff => llff::read(src, opts)?,
        Format::Colmap => colmap::read(src, opts)?,
    };
    // Errors about a name point at the file that holds it, where there is one.
    let names_from = match format {
        Format::Camdict if src.is_dir() => src.join("cam_dict_norm.json"),
        Format::Llff if src.is_dir() => src.join("poses_bounds.npy"),
        _ => src.to_path_buf(),
    };
    ds.assign_names(&names_from)?;
    ds.provenance
        .insert("format".into(), format!("{format:?}").to_lowercase());
    ds.provenance
        .insert("source".into(), src.display().to_string());
    ds.validate(src)?;
    Ok(ds)
}

/// The most bytes a text file of a capture or camera path may have (a bound on what an
/// untrusted file makes us read).
pub const MAX_TEXT_BYTES: u64 = crate::io::bounded::MAX_TEXT_BYTES;

/// Reads a text file of a capture (camera files, JSON): a regular file of at most
/// [`MAX_TEXT_BYTES`] (`crate::io::bounded`).
pub(crate) fn read_text(path: &Path) -> Result<String, DatasetError> {
    crate::io::bounded::read_text(path).map_err(|cause| DatasetError::Io {
        path: path.into(),
        cause,
    })
}

/// Reads a binary file of a capture (COLMAP `.bin`, `.npy`): a regular file of at most
/// [`MAX_TEXT_BYTES`].
pub(crate) fn read_binary(path: &Path) -> Result<Vec<u8>, DatasetError> {
    crate::io::bounded::read(path, MAX_TEXT_BYTES).map_err(|cause| DatasetError::Io {
        path: path.into(),
        cause,
    })
}

pub(crate) fn json_num(v: &serde_json::Value, path: &Path, key: &str) -> Result<f64, DatasetError> {
    let x = v
        .as_f64()
        .ok_or_else(|| invalid(path, format!("`{key}` is not a number")))?;
    if !x.is_finite() {
        return Err(invalid(path, format!("`{key}` is not finite")));
    }
    Ok(x)
}

/// A 4x4 row-major matrix from JSON: 16 numbers flat, or 4 rows of 4.
pub(crate) fn json_mat4(
    v: &serde_json::Value,
    path: &Path,
    key: &str,
) -> Result<[[f64; 4]; 4], DatasetError> {
    let flat: Vec<&serde_json::Value> = match v.as_array() {
        Some(rows) if rows.len() == 4 && rows.iter().all(|r| r.is_array()) => rows
            .iter()
            .flat_map(|r| r.as_array().into_iter().flatten())
            .collect(),
        Some(a) => a.iter().collect(),
        None => return Err(invalid(path, format!("`{key}` must be a 4x4 matrix"))),
    };
    if flat.len() != 16 {
        return Err(invalid(
            path,
            format!(
                "`{key}` must hold 16 numbers (a 4x4 matrix), found {}",
                flat.len()
            ),
        ));
    }
    let mut m = [[0.0; 4]; 4];
    for (i, x) in flat.iter().enumerate() {
        m[i / 4][i % 4] = json_num(x, path, key)?;
    }
    Ok(m)
}

/// Width and height of an image file, read from its header.
pub(crate) fn image_size(path: &Path) -> Result<(usize, usize), DatasetError> {
    let (w, h) = crate::image_io::image_dimensions(path).map_err(|e| invalid(path, e))?;
    Ok((w as usize, h as usize))
}

/// `dir/rel` for a path `rel` that a capture file (`file`) names in its entry `entry`: refused
/// where `rel` is absolute, names a drive, or climbs out of `dir` with `..` (a capture's images
/// stay inside the capture), naming the entry. `.` components and a `./` prefix are fine.
pub(crate) fn inside(
    dir: &Path,
    rel: &str,
    file: &Path,
    entry: &str,
) -> Result<PathBuf, DatasetError> {
    use std::path::Component;
    let p = Path::new(rel);
    let bad = p
        .components()
        .any(|c| !matches!(c, Component::Normal(_) | Component::CurDir))
        || rel.contains('\0')
        // A Windows drive or UNC prefix read on another system, and backslash climbs.
        || rel.starts_with('\\')
        || rel.split(['/', '\\']).any(|c| c == "..")
        || rel.get(1..2) == Some(":");
    if bad {
        return Err(invalid(
            file,
            format!("{entry}: `{rel}` is not a path inside the capture ({}); an image path must be relative, without `..`", dir.display()),
        ));
    }
    Ok(dir.join(p))
}

/// `base` as given, or with one of the usual image extensions appended.
pub(crate) fn find_image(base: &Path) -> Option<PathBuf> {
    if base.is_file() {
        return Some(base.to_path_buf());
    }
    ["png", "jpg", "jpeg", "PNG", "JPG", "JPEG"]
        .iter()
        .map(|e| PathBuf::from(format!("{}.{e}", base.display())))
        .find(|p| p.is_file())
}

/// Image files of a folder, sorted by name.
pub(crate) fn list_images(dir: &Path) -> Result<Vec<PathBuf>, DatasetError> {
    let rd = std::fs::read_dir(dir).map_err(|cause| DatasetError::Io {
        path: dir.into(),
        cause,
    })?;
    let mut v: Vec<PathBuf> = rd
        .flatten()
        .map(|e| e.path())
        .filter(|p| {
            p.extension()
                .map(|e| {
                    matches!(
                        e.to_string_lossy().to_lowercase().as_str(),
                        "png" | "jpg" | "jpeg"
                    )
                })
                .unwrap_or(false)
        })
        .collect();
    v.sort();
    Ok(v)
}

/// The official LLFF hold-out: every 8th view (sorted index % 8 == 0) is a test view.
pub(crate) fn split_every_8th(
    views: Vec<super::dataset::View>,
) -> std::collections::BTreeMap<String, Vec<super::dataset::View>> {
    let mut splits = std::collections::BTreeMap::new();
    let (mut train, mut test) = (Vec::new(), Vec::new());
    for (i, v) in views.into_iter().enumerate() {
        if i % 8 == 0 {
            test.push(v)
        } else {
            train.push(v)
        }
    }
    splits.insert("train".to_string(), train);
    if !test.is_empty() {
        splits.insert("test".to_string(), test);
    }
    splits
}
