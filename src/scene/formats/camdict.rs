//! NeRF++ `cam_dict_norm.json`: `{image_name: {"K": [16], "W2C": [16], "img_size": [W, H]}}`,
//! row-major 4x4s (OpenCV axes). Images from `image/`, `images/` or `rgb/` beside the file.
//! Split: every 8th view (sorted name) is a test view.

use std::path::Path;

use super::{find_image, image_size, json_mat4, read_text, ReadOptions};
use crate::scene::dataset::{invalid, Dataset, DatasetError, View};
use crate::scene::geometry::rigid_inverse;

pub fn read(src: &Path, opts: &ReadOptions) -> Result<Dataset, DatasetError> {
    let path = if src.is_file() {
        src.to_path_buf()
    } else {
        src.join("cam_dict_norm.json")
    };
    let dir = path.parent().unwrap_or(Path::new(".")).to_path_buf();
    let root: serde_json::Value = serde_json::from_str(&read_text(&path)?)
        .map_err(|e| invalid(&path, format!("not JSON: {e}")))?;
    let obj = root
        .as_object()
        .ok_or_else(|| invalid(&path, "expected an object {image_name: {K, W2C}}"))?;
    let mut names: Vec<&String> = obj.keys().collect();
    names.sort();
    let f = opts.downscale.max(1);
    let mut views = Vec::new();
    for name in names {
        let e = &obj[name];
        let k = json_mat4(
            e.get("K")
                .ok_or_else(|| invalid(&path, format!("`{name}.K` missing")))?,
            &path,
            &format!("{name}.K"),
        )?;
        let w2c = json_mat4(
            e.get("W2C")
                .ok_or_else(|| invalid(&path, format!("`{name}.W2C` missing")))?,
            &path,
            &format!("{name}.W2C"),
        )?;
        crate::scene::matrix_txt::check_pose(&w2c, &path).map_err(|_| {
            invalid(
                &path,
                format!("`{name}.W2C` is not a rigid transform (rotation + translation)"),
            )
        })?;
        let stem = Path::new(name)
            .file_stem()
            .map(|s| s.to_string_lossy().to_string())
            .unwrap_or_else(|| name.clone());
        super::inside(&dir, name, &path, &format!("key `{name}`"))?;
        let image = ["image", "images", "rgb"].iter().find_map(|d| {
            find_image(&dir.join(d).join(name)).or_else(|| find_image(&dir.join(d).join(&stem)))
        });
        let (w, h) = match (e.get("img_size").and_then(|s| s.as_array()), &image) {
            (Some(s), _) if s.len() == 2 => (
                s[0].as_u64().unwrap_or(0) as usize,
                s[1].as_u64().unwrap_or(0) as usize,
            ),
            (_, Some(p)) => image_size(p)?,
            _ => {
                return Err(invalid(
                    &path,
                    format!(
                        "`{name}`: no `img_size` and no image found in image/, images/ or rgb/"
                    ),
                ))
            }
        };
        let mut kk = k;
        for r in kk.iter_mut().take(2) {
            for c in r.iter_mut().take(3) {
                *c /= f as f64;
            }
        }
        views.push(View {
            // The name as the file has it: `formats::read` reduces it to a safe, unique stem.
            name: name.clone(),
            image,
            mask: None,
            width: w / f,
            height: h / f,
            intrinsics: kk,
            c2w: rigid_inverse(&w2c),
            near: None,
            far: None,
            distortion: None,
        });
    }
    Ok(Dataset {
        splits: super::split_every_8th(views),
        ..Default::default()
    })
}
