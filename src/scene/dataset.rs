//! The one in-memory dataset every reader returns: per split, per view the image (path), optional
//! mask, size, 4x4 intrinsics and camera-to-world in OpenCV axes (x right, y down, z forward),
//! plus the similarity transform applied by normalisation.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::geometry::{centre, Mat4};

/// The largest side of a view, in pixels.
pub const MAX_SIDE: usize = 1 << 16;
/// The most pixels a view may have (256 Mpx; the renderer's own bound).
pub const MAX_VIEW_PIXELS: u64 = 1 << 28;

/// Why a capture could not be read. Every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    #[error("{path}: cannot read: {cause}")]
    Io {
        path: PathBuf,
        cause: std::io::Error,
    },
    #[error("{path}: {reason}")]
    Invalid { path: PathBuf, reason: String },
    #[error(transparent)]
    Matrix(#[from] super::matrix_txt::MatrixError),
    #[error("camera `{view}` of split `{split}` is at distance {radius:.4} from the origin, outside the unit sphere: NeRF++ needs every camera inside it (normalize the scene into it on import)")]
    OutsideSphere {
        split: String,
        view: String,
        radius: f64,
    },
    #[error("{}: cannot tell the capture format (no train/pose/, transforms*.json, poses_bounds.npy, cam_dict_norm.json or COLMAP cameras.{{txt,bin}})", path.display())]
    UnknownFormat { path: PathBuf },
    #[error("{}: a dataparser transform or scene similarity applies to nerfstudio camera paths; this is not one", path.display())]
    TransformOfNoCameraPath { path: PathBuf },
    /// Images over the pixel budget ([`crate::image_io::image_pixel_budget`]), found from
    /// their headers before anything is decoded.
    #[error("{}: {what} {pixels} pixels, over the image budget of {budget} pixels (12 bytes each in memory): nothing was decoded", path.display())]
    OverImageBudget {
        path: PathBuf,
        what: String,
        pixels: u64,
        budget: u64,
    },
}

pub fn invalid(path: &Path, reason: impl Into<String>) -> DatasetError {
    DatasetError::Invalid {
        path: path.into(),
        reason: reason.into(),
    }
}

/// One posed view.
#[derive(Clone, Debug, PartialEq)]
pub struct View {
    pub name: String,
    /// Image file, if the split has images (camera paths have none).
    pub image: Option<PathBuf>,
    pub mask: Option<PathBuf>,
    pub width: usize,
    pub height: usize,
    pub intrinsics: Mat4,
    pub c2w: Mat4,
    /// Per-view near bound, where the format provides one.
    pub near: Option<f64>,
    pub far: Option<f64>,
    /// Lens distortion of the source image (removed when the image is written).
    pub distortion: Option<Distortion>,
}

impl View {
    /// A camera without an image (a camera-path frame): `width`x`height`, intrinsics `k`.
    pub fn without_image(name: String, width: usize, height: usize, k: Mat4, c2w: Mat4) -> Self {
        Self {
            name,
            image: None,
            mask: None,
            width,
            height,
            intrinsics: k,
            c2w,
            near: None,
            far: None,
            distortion: None,
        }
    }
}

/// `x_new = scale · (x_old + translate)`: what normalisation applied to camera centres.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Similarity {
    pub translate: [f64; 3],
    pub scale: f64,
}

impl Default for Similarity {
    fn default() -> Self {
        Self {
            translate: [0.0; 3],
            scale: 1.0,
        }
    }
}

impl Similarity {
    /// The `transform` of a dataset's `scene.json` (identity where absent); `path` names the
    /// file in errors. The scale must be finite and > 0, the translation finite.
    pub fn from_scene_json(v: &serde_json::Value, path: &Path) -> Result<Self, DatasetError> {
        let Some(t) = v.get("transform") else {
            return Ok(Self::default());
        };
        let s: Self = serde_json::from_value(t.clone())
            .map_err(|e| invalid(path, format!("`transform`: {e}")))?;
        if !(s.scale.is_finite() && s.scale > 0.0 && s.translate.iter().all(|x| x.is_finite())) {
            return Err(invalid(
                path,
                "`transform`: the scale must be finite and > 0, the translation finite",
            ));
        }
        Ok(s)
    }

    pub fn apply(&self, p: [f64; 3]) -> [f64; 3] {
        [0, 1, 2].map(|i| self.scale * (p[i] + self.translate[i]))
    }
    /// Maps a normalised point back to the capture's coordinates.
    pub fn invert(&self, p: [f64; 3]) -> [f64; 3] {
        [0, 1, 2].map(|i| p[i] / self.scale - self.translate[i])
    }
}

#[derive(Clone, Debug, Default, PartialEq)]
pub struct Dataset {
    /// Split name (`train`, `test`, `validation`, `camera_path`) → views.
    pub splits: BTreeMap<String, Vec<View>>,
    pub transform: Similarity,
    /// Where the data came from (format, source path), for `scene.json`.
    pub provenance: BTreeMap<String, String>,
    pub warnings: Vec<String>,
    /// Views whose file names are not simply their name's stem in the capture (two views of a
    /// split shared a stem, see [`super::names`]): split → file name → name in the capture.
    pub view_names: BTreeMap<String, BTreeMap<String, String>>,
}

impl Dataset {
    pub fn views(&self) -> impl Iterator<Item = (&str, &View)> {
        self.splits
            .iter()
            .flat_map(|(s, v)| v.iter().map(move |view| (s.as_str(), view)))
    }

    /// NeRF++ normalisation (official `normalize_cam_dict`): translate the mean camera centre of
    /// all views to the origin, then scale so that the farthest camera lies at
    /// `target_radius / 1.1` (`radius = 1.1·max distance → target_radius`).
    pub fn normalize(&mut self, target_radius: f64) {
        let centres: Vec<glam::DVec3> = self
            .views()
            .map(|(_, v)| glam::DVec3::from(centre(&v.c2w)))
            .collect();
        if centres.is_empty() {
            return;
        }
        let mean_v = centres.iter().copied().sum::<glam::DVec3>() / centres.len() as f64;
        let mean: [f64; 3] = mean_v.into();
        let diag = centres
            .iter()
            .map(|c| c.distance(mean_v))
            .fold(0.0, f64::max);
        let radius = diag * 1.1;
        let scale = if radius > 0.0 {
            target_radius / radius
        } else {
            1.0
        };
        let step = Similarity {
            translate: mean.map(|m| -m),
            scale,
        };
        for views in self.splits.values_mut() {
            for v in views {
                for (i, row) in v.c2w.iter_mut().take(3).enumerate() {
                    row[3] = scale * (row[3] - mean[i]);
                }
                v.near = v.near.map(|x| x * scale);
                v.far = v.far.map(|x| x * scale);
            }
        }
        // Compose with an earlier normalisation: x'' = s2·(s1·(x + t1) + t2) = s1s2·(x + t1 + t2/s1).
        let prev = self.transform;
        self.transform = Similarity {
            translate: [0, 1, 2].map(|i| prev.translate[i] + step.translate[i] / prev.scale),
            scale: prev.scale * step.scale,
        };
    }

    /// Every camera must lie strictly inside the unit sphere.
    pub fn check_inside_sphere(&self) -> Result<(), DatasetError> {
        for (split, v) in self.views() {
            let c = centre(&v.c2w);
            let radius = (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt();
            if !(radius < 1.0) {
                return Err(DatasetError::OutsideSphere {
                    split: split.into(),
                    view: v.name.clone(),
                    radius,
                });
            }
        }
        Ok(())
    }

    /// Structural checks shared by all readers: non-empty splits, one resolution per split,
    /// finite matrices, rotations that are rotations.
    pub fn validate(&self, source: &Path) -> Result<(), DatasetError> {
        if self.splits.values().all(|v| v.is_empty()) {
            return Err(invalid(source, "no views found"));
        }
        for (split, views) in &self.splits {
            if views.is_empty() {
                return Err(invalid(source, format!("split `{split}` is empty")));
            }
            let (w, h) = (views[0].width, views[0].height);
            // Every size later becomes a u32 image extent and a pixel count that is allocated:
            // bounded here, where the file is named.
            if w == 0
                || h == 0
                || w > MAX_SIDE
                || h > MAX_SIDE
                || (w as u64) * (h as u64) > MAX_VIEW_PIXELS
            {
                return Err(invalid(
                    source,
                    format!(
                        "`{}` is {w}x{h}: each side must be 1..={MAX_SIDE} and the view at most {MAX_VIEW_PIXELS} pixels",
                        views[0].name
                    ),
                ));
            }
            for v in views {
                if (v.width, v.height) != (w, h) {
                    return Err(invalid(
                        source,
                        format!(
                            "split `{split}` mixes resolutions: `{}` is {}x{}, `{}` is {w}x{h}",
                            v.name, v.width, v.height, views[0].name
                        ),
                    ));
                }
                let at = v.image.clone().unwrap_or_else(|| source.join(&v.name));
                super::matrix_txt::check_pose(&v.c2w, &at)?;
                super::matrix_txt::check_intrinsics(&v.intrinsics, &at)?;
                v.camera()
                    .check()
                    .map_err(|why| invalid(&at, format!("view `{}`: {why}", v.name)))?;
            }
        }
        Ok(())
    }
}

impl View {
    /// The pinhole camera of this view (for ray generation).
    pub fn camera(&self) -> crate::rays::Camera {
        crate::rays::Camera {
            width: self.width,
            height: self.height,
            intrinsics: self.intrinsics,
            c2w: self.c2w,
        }
    }

    /// This view at another resolution, intrinsics rescaled (fx, cx by the width ratio; fy, cy
    /// by the height ratio).
    pub fn resized(&self, width: usize, height: usize) -> View {
        let (sx, sy) = (
            width as f64 / self.width as f64,
            height as f64 / self.height as f64,
        );
        let mut k = self.intrinsics;
        k[0][0] *= sx;
        k[0][1] *= sx;
        k[0][2] *= sx;
        k[1][1] *= sy;
        k[1][2] *= sy;
        View {
            width,
            height,
            intrinsics: k,
            ..self.clone()
        }
    }
}

/// OpenCV radial-tangential distortion (k1, k2, p1, p2) of normalised coordinates.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Distortion {
    pub k1: f64,
    pub k2: f64,
    pub p1: f64,
    pub p2: f64,
}

impl Distortion {
    pub fn is_zero(&self) -> bool {
        self.k1 == 0.0 && self.k2 == 0.0 && self.p1 == 0.0 && self.p2 == 0.0
    }
    /// Distorted normalised coordinates of the ideal (undistorted) point (x, y).
    pub fn apply(&self, x: f64, y: f64) -> (f64, f64) {
        let r2 = x * x + y * y;
        let radial = 1.0 + self.k1 * r2 + self.k2 * r2 * r2;
        (
            x * radial + 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x),
            y * radial + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y,
        )
    }
}
