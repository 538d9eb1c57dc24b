//! nerfstudio camera paths (`camera_path.json` as its viewer exports it): `camera_type`
//! `perspective`, `render_width` / `render_height`, `fps`, and per entry of `camera_path` a
//! row-major 4x4 `camera_to_world` in OpenGL camera axes (x right, y up, z back) and the
//! vertical `fov` in degrees (`aspect` is width / height).
//!
//! Frames. A path drawn in nerfstudio's viewer is in nerfstudio's world: its dataparser moved
//! the capture's poses by `dataparser_transforms.json` (`c2w_ns = s · (T · c2w)`, T a 3x4 rigid
//! transform, s a scale on the translation). Given that file, the path is taken back to the
//! capture's frame; given the target dataset's `scene.json` (what `nerfpp import` applied,
//! `normalised = scale · (x + translate)`), it is moved on into the NeRF++-normalised frame.
//! This is exact where the nerfpp dataset was imported from the same capture (the same
//! `transforms.json`) nerfstudio trained on. Without either file the path is taken as it is.

use std::path::Path;

use super::dataset::{invalid, DatasetError, Similarity, View};
use glam::{DMat3, DVec3};

use super::formats::read_text;
use super::geometry::{centre, opengl_to_opencv, pinhole, rigid, rotation, Mat4};

/// nerfstudio's `dataparser_transforms.json`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DataparserTransform {
    /// The 3x4 `transform` (rotation | translation).
    pub transform: [[f64; 4]; 3],
    pub scale: f64,
}

impl DataparserTransform {
    pub fn read(path: &Path) -> Result<Self, DatasetError> {
        let text = read_text(path)?;
        let v: serde_json::Value =
            serde_json::from_str(&text).map_err(|e| invalid(path, format!("not JSON: {e}")))?;
        let rows = v["transform"]
            .as_array()
            .filter(|r| r.len() == 3)
            .ok_or_else(|| invalid(path, "`transform` must be a 3x4 matrix"))?;
        let mut t = [[0.0; 4]; 3];
        for (i, r) in rows.iter().enumerate() {
            let r = r
                .as_array()
                .filter(|r| r.len() == 4)
                .ok_or_else(|| invalid(path, "`transform` must be a 3x4 matrix"))?;
            for (j, x) in r.iter().enumerate() {
                t[i][j] = x
                    .as_f64()
                    .filter(|x| x.is_finite())
                    .ok_or_else(|| invalid(path, "`transform`: not finite numbers"))?;
            }
        }
        let scale = v["scale"]
            .as_f64()
            .filter(|s| s.is_finite() && *s > 0.0)
            .ok_or_else(|| invalid(path, "`scale` must be a number > 0"))?;
        let mut m4 = [[0.0; 4]; 4];
        m4[..3].copy_from_slice(&t);
        m4[3] = [0.0, 0.0, 0.0, 1.0];
        super::matrix_txt::check_pose(&m4, path)?;
        Ok(Self {
            transform: t,
            scale,
        })
    }

    /// The rotation and translation of `transform`.
    fn parts(&self) -> (DMat3, DVec3) {
        let t = &self.transform;
        let r = DMat3::from_cols_array_2d(&[0, 1, 2].map(|j| [t[0][j], t[1][j], t[2][j]]));
        (r, DVec3::new(t[0][3], t[1][3], t[2][3]))
    }

    /// Takes a camera-to-world of nerfstudio's world back to the capture's frame:
    /// `R = Tᵣᵀ·R_ns`, `t = Tᵣᵀ·(t_ns / s − Tₜ)`.
    pub fn invert(&self, c2w: &Mat4) -> Mat4 {
        let (r, t) = self.parts();
        let rt = r.transpose();
        rigid(
            rt * rotation(c2w),
            rt * (DVec3::from(centre(c2w)) / self.scale - t),
        )
    }

    /// The forward map (capture → nerfstudio's world), for writing paths:
    /// `R_ns = Tᵣ·R`, `t_ns = s·(Tᵣ·t + Tₜ)`.
    pub fn apply(&self, c2w: &Mat4) -> Mat4 {
        let (r, t) = self.parts();
        rigid(
            r * rotation(c2w),
            self.scale * (r * DVec3::from(centre(c2w)) + t),
        )
    }
}

/// The similarity of a dataset's `scene.json` (`transform`; identity where absent).
pub fn scene_similarity(path: &Path) -> Result<Similarity, DatasetError> {
    let v: serde_json::Value = serde_json::from_str(&read_text(path)?)
        .map_err(|e| invalid(path, format!("not JSON: {e}")))?;
    Similarity::from_scene_json(&v, path)
}

/// Whether a JSON value is a nerfstudio camera path (it has a `camera_path` list).
pub fn is_camera_path(v: &serde_json::Value) -> bool {
    v.get("camera_path").is_some_and(|c| c.is_array())
}

/// A parsed nerfstudio camera path.
pub struct CameraPath {
    pub views: Vec<View>,
    pub fps: Option<f64>,
}

/// Parses a nerfstudio camera path (see the module docs for the frames).
pub fn parse_camera_path(
    v: &serde_json::Value,
    path: &Path,
    dataparser: Option<&DataparserTransform>,
    scene: Option<&Similarity>,
) -> Result<CameraPath, DatasetError> {
    match v["camera_type"].as_str() {
        Some("perspective") | None => {}
        Some(other) => {
            return Err(invalid(
                path,
                format!("camera_type `{other}`: only perspective cameras are supported"),
            ))
        }
    }
    let dim = |key: &str| super::path::json_dim(v, key, path);
    let (w, h) = (dim("render_width")?, dim("render_height")?);
    let fps = match v.get("fps") {
        None | Some(serde_json::Value::Null) => None,
        Some(f) => Some(
            f.as_f64()
                .filter(|f| f.is_finite() && *f > 0.0 && *f <= 1000.0)
                .ok_or_else(|| invalid(path, format!("`fps` {f}: must be in (0, 1000]")))?,
        ),
    };
    let frames = v["camera_path"]
        .as_array()
        .expect("checked by is_camera_path");
    if frames.len() > super::path::MAX_PATH_FRAMES {
        return Err(invalid(path, format!("{} frames: too many", frames.len())));
    }
    frames
        .iter()
        .enumerate()
        .map(|(i, f)| {
            let a: Vec<f64> = f["camera_to_world"]
                .as_array()
                .ok_or_else(|| invalid(path, format!("camera_path[{i}].camera_to_world missing")))?
                .iter()
                .map(|x| x.as_f64().filter(|x| x.is_finite()))
                .collect::<Option<_>>()
                .ok_or_else(|| {
                    invalid(path, format!("camera_path[{i}].camera_to_world: not finite numbers"))
                })?;
            if a.len() != 16 {
                return Err(invalid(
                    path,
                    format!("camera_path[{i}].camera_to_world: 16 numbers expected, found {}", a.len()),
                ));
            }
            let gl: Mat4 = [0, 1, 2, 3].map(|r| [a[4 * r], a[4 * r + 1], a[4 * r + 2], a[4 * r + 3]]);
            super::matrix_txt::check_pose(&gl, path).map_err(|e| {
                invalid(path, format!("camera_path[{i}].camera_to_world is not rigid: {e}"))
            })?;
            let fov = f["fov"]
                .as_f64()
                .ok_or_else(|| invalid(path, format!("camera_path[{i}].fov missing")))?;
            if !(fov.is_finite() && fov > 0.0 && fov < 180.0) {
                return Err(invalid(
                    path,
                    format!("camera_path[{i}].fov {fov}: a vertical field of view in degrees must lie in (0, 180)"),
                ));
            }
            let mut c2w = gl;
            if let Some(d) = dataparser {
                c2w = d.invert(&c2w);
            }
            let mut c2w = opengl_to_opencv(&c2w);
            if let Some(s) = scene {
                let c = s.apply([c2w[0][3], c2w[1][3], c2w[2][3]]);
                for (r, x) in c.iter().enumerate() {
                    c2w[r][3] = *x;
                }
            }
            let fy = 0.5 * h as f64 / (0.5 * fov.to_radians()).tan();
            let k = pinhole(fy, fy, w as f64 / 2.0, h as f64 / 2.0);
            Ok(View::without_image(format!("{i:05}"), w, h, k, c2w))
        })
        .collect::<Result<Vec<_>, _>>()
        .map(|views| CameraPath { views, fps })
}

/// A nerfstudio camera path of `views` (NeRF++ frame and OpenCV axes; `dataparser` maps them
/// into nerfstudio's world where given). The vertical field of view comes from fy.
pub fn camera_path_json(
    views: &[View],
    fps: f64,
    dataparser: Option<&DataparserTransform>,
) -> serde_json::Value {
    let (w, h) = views.first().map(|v| (v.width, v.height)).unwrap_or((1, 1));
    let frames: Vec<serde_json::Value> = views
        .iter()
        .map(|v| {
            let mut gl = opengl_to_opencv(&v.c2w);
            if let Some(d) = dataparser {
                gl = d.apply(&gl);
            }
            let fov = 2.0
                * (0.5 * v.height as f64 / v.intrinsics[1][1])
                    .atan()
                    .to_degrees();
            serde_json::json!({
                "camera_to_world": gl.iter().flatten().collect::<Vec<_>>(),
                "fov": fov,
                "aspect": v.width as f64 / v.height as f64,
            })
        })
        .collect();
    serde_json::json!({
        "camera_type": "perspective",
        "render_width": w,
        "render_height": h,
        "fps": fps,
        "seconds": views.len() as f64 / fps,
        "is_cycle": false,
        "smoothness_value": 0.0,
        "camera_path": frames,
    })
}
