//! Blender / instant-ngp `transforms*.json`: OpenGL camera-to-world `transform_matrix` per frame;
//! intrinsics from `camera_angle_x` (square pixels, centred) or `fl_x/fl_y/cx/cy/w/h` (top level
//! or per frame); `file_path` with or without extension; frames whose image is missing are
//! skipped with a warning; lens distortion (`k1, k2, p1, p2`) is removed when images are written.
//! `transforms_{train,val,test}.json` give the splits; a single `transforms.json` is split every 8th.

use std::path::Path;

use super::{find_image, image_size, json_mat4, json_num, read_text, Distortion, ReadOptions};
use crate::scene::dataset::{invalid, Dataset, DatasetError, View};
use crate::scene::geometry::{opengl_to_opencv, pinhole};

fn read_file(
    path: &Path,
    opts: &ReadOptions,
    warnings: &mut Vec<String>,
) -> Result<Vec<View>, DatasetError> {
    let root: serde_json::Value = serde_json::from_str(&read_text(path)?)
        .map_err(|e| invalid(path, format!("not JSON: {e}")))?;
    let dir = path.parent().unwrap_or(Path::new("."));
    let frames = root
        .get("frames")
        .and_then(|f| f.as_array())
        .ok_or_else(|| invalid(path, "`frames` missing or not a list"))?;
    let get =
        |frame: &serde_json::Value, key: &str| frame.get(key).or_else(|| root.get(key)).cloned();
    let mut views = Vec::new();
    for (i, frame) in frames.iter().enumerate() {
        let key = |k: &str| format!("frames[{i}].{k}");
        let fp = frame
            .get("file_path")
            .and_then(|v| v.as_str())
            .ok_or_else(|| invalid(path, format!("`{}` missing", key("file_path"))))?;
        let Some(image) = find_image(&super::inside(dir, fp, path, &key("file_path"))?) else {
            warnings.push(format!(
                "{}: frame {i} ({fp}): image missing, skipped",
                path.display()
            ));
            continue;
        };
        let m = json_mat4(
            frame
                .get("transform_matrix")
                .ok_or_else(|| invalid(path, format!("`{}` missing", key("transform_matrix"))))?,
            path,
            &key("transform_matrix"),
        )?;
        let c2w = opengl_to_opencv(&m);
        let (iw, ih) = image_size(&image)?;
        let num = |k: &str| -> Result<Option<f64>, DatasetError> {
            get(frame, k).map(|v| json_num(&v, path, k)).transpose()
        };
        let (w, h) = (
            num("w")?.map(|v| v as usize).unwrap_or(iw),
            num("h")?.map(|v| v as usize).unwrap_or(ih),
        );
        if (w, h) != (iw, ih) {
            return Err(invalid(
                path,
                format!(
                    "frame {i}: w x h = {w}x{h} but {} is {iw}x{ih}",
                    image.display()
                ),
            ));
        }
        let (fx, fy) = match (num("fl_x")?, num("fl_y")?, num("camera_angle_x")?) {
            (Some(fx), fy, _) => (fx, fy.unwrap_or(fx)),
            (None, _, Some(ax)) => {
                let f = 0.5 * w as f64 / (0.5 * ax).tan();
                let fy = num("camera_angle_y")?
                    .map(|ay| 0.5 * h as f64 / (0.5 * ay).tan())
                    .unwrap_or(f);
                (f, fy)
            }
            _ => {
                return Err(invalid(
                    path,
                    format!("frame {i}: no focal length (`fl_x` or `camera_angle_x`)"),
                ))
            }
        };
        let (cx, cy) = (
            num("cx")?.unwrap_or(w as f64 / 2.0),
            num("cy")?.unwrap_or(h as f64 / 2.0),
        );
        let d = Distortion {
            k1: num("k1")?.unwrap_or(0.0),
            k2: num("k2")?.unwrap_or(0.0),
            p1: num("p1")?.unwrap_or(0.0),
            p2: num("p2")?.unwrap_or(0.0),
        };
        for k in ["k3", "k4", "fisheye", "is_fisheye"] {
            if get(frame, k)
                .map(|v| {
                    v.as_f64()
                        .map(|x| x != 0.0)
                        .unwrap_or(v.as_bool().unwrap_or(false))
                })
                .unwrap_or(false)
            {
                return Err(invalid(path, format!("frame {i}: `{k}` (fisheye / higher-order distortion) is not supported; undistort the images first")));
            }
        }
        let f = opts.downscale.max(1);
        // The path as the file has it: `formats::read` reduces it to a safe, unique stem.
        let name = if fp.trim().is_empty() {
            format!("{i:05}")
        } else {
            fp.to_string()
        };
        let view = View {
            name,
            image: Some(image),
            mask: None,
            width: w / f,
            height: h / f,
            intrinsics: pinhole(fx / f as f64, fy / f as f64, cx / f as f64, cy / f as f64),
            c2w,
            near: None,
            far: None,
            distortion: (!d.is_zero()).then_some(d),
        };
        view.camera()
            .check()
            .map_err(|why| invalid(path, format!("frame {i} ({fp}): {why}")))?;
        views.push(view);
    }
    Ok(views)
}

pub fn read(src: &Path, opts: &ReadOptions) -> Result<Dataset, DatasetError> {
    let mut ds = Dataset::default();
    if src.is_file() {
        let views = read_file(src, opts, &mut ds.warnings)?;
        ds.splits = super::split_every_8th(views);
    } else if src.join("transforms_train.json").is_file() {
        for (file, split) in [
            ("transforms_train.json", "train"),
            ("transforms_val.json", "validation"),
            ("transforms_test.json", "test"),
        ] {
            let p = src.join(file);
            if p.is_file() {
                let views = read_file(&p, opts, &mut ds.warnings)?;
                ds.splits.insert(split.to_string(), views);
            }
        }
    } else {
        let views = read_file(&src.join("transforms.json"), opts, &mut ds.warnings)?;
        ds.splits = super::split_every_8th(views);
    }
    if ds.views().any(|(_, v)| v.distortion.is_some()) {
        ds.warnings
            .push("lens distortion (k1, k2, p1, p2) is removed when the images are written".into());
    }
    Ok(ds)
}
