//! The NeRF++ layout: `DIR/{train,test,validation,camera_path}/{rgb,pose,intrinsics,mask}/NAME.*`,
//! 4x4 row-major text files, optional `min_depth/` and `max_depth.txt`; image-less splits
//! (camera_path) allowed. Sizes of image-less splits come from `scene.json` when present, else
//! from the principal point (`W = 2·cx`, `H = 2·cy`). Also the writer `nerfpp import` uses.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde_json::json;

use super::{find_image, image_size, list_images, read_text};
use crate::scene::dataset::{invalid, Dataset, DatasetError, Similarity, View};
use crate::scene::matrix_txt;

pub const SPLITS: [&str; 4] = ["train", "test", "validation", "camera_path"];

fn stems(dir: &Path, ext: &str) -> Result<Vec<(String, PathBuf)>, DatasetError> {
    let rd = std::fs::read_dir(dir).map_err(|cause| DatasetError::Io {
        path: dir.into(),
        cause,
    })?;
    let mut v: Vec<(String, PathBuf)> = rd
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().map(|e| e == ext).unwrap_or(false))
        .map(|p| {
            (
                p.file_stem()
                    .map(|s| s.to_string_lossy().to_string())
                    .unwrap_or_default(),
                p,
            )
        })
        .collect();
    v.sort();
    Ok(v)
}

/// A text file holding one finite number, if it exists.
fn read_optional_number(p: &Path) -> Result<Option<f64>, DatasetError> {
    if !p.is_file() {
        return Ok(None);
    }
    let v: f64 = read_text(p)?
        .trim()
        .parse()
        .map_err(|e| invalid(p, format!("not a number: {e}")))?;
    if !v.is_finite() {
        return Err(invalid(p, "not finite"));
    }
    Ok(Some(v))
}

pub fn read(dir: &Path, opts: &super::ReadOptions) -> Result<Dataset, DatasetError> {
    let f = opts.downscale.max(1);
    let scene_json: Option<serde_json::Value> = {
        let p = dir.join("scene.json");
        if p.is_file() {
            serde_json::from_str(&read_text(&p)?)
                .map_err(|e| invalid(&p, format!("not JSON: {e}")))
                .map(Some)?
        } else {
            None
        }
    };
    let mut ds = Dataset::default();
    if let Some(s) = &scene_json {
        ds.transform = Similarity::from_scene_json(s, &dir.join("scene.json"))?;
    }
    for split in SPLITS {
        let sdir = dir.join(split);
        if !sdir.join("pose").is_dir() {
            continue;
        }
        let size_hint = scene_json
            .as_ref()
            .and_then(|s| s["splits"][split]["size"].as_array().cloned())
            .filter(|s| s.len() == 2)
            .map(|s| {
                (
                    s[0].as_u64().unwrap_or(0) as usize,
                    s[1].as_u64().unwrap_or(0) as usize,
                )
            });
        let views = read_split(&sdir, size_hint, f)?;
        ds.splits.insert(split.to_string(), views);
    }
    if ds.splits.is_empty() {
        return Err(invalid(
            dir,
            "no NeRF++ split found (expected train/pose/, test/pose/, ...)",
        ));
    }
    Ok(ds)
}

/// Reads one split folder (`pose/` and `intrinsics/` text files, optional `rgb/`, `mask/`,
/// `min_depth/`, `max_depth.txt`). Image-less views take their size from `size_hint` (the
/// dataset's `scene.json`), else from the principal point; `f` downscales.
pub fn read_split(
    sdir: &Path,
    size_hint: Option<(usize, usize)>,
    f: usize,
) -> Result<Vec<View>, DatasetError> {
    let f = f.max(1);
    let poses = stems(&sdir.join("pose"), "txt")?;
    let intr = stems(&sdir.join("intrinsics"), "txt")?;
    if poses.len() != intr.len() {
        return Err(invalid(
            sdir,
            format!(
                "{} pose files but {} intrinsics files",
                poses.len(),
                intr.len()
            ),
        ));
    }
    let images = if sdir.join("rgb").is_dir() {
        list_images(&sdir.join("rgb"))?
    } else {
        Vec::new()
    };
    if !images.is_empty() && images.len() != poses.len() {
        return Err(invalid(
            &sdir.join("rgb"),
            format!("{} images for {} poses", images.len(), poses.len()),
        ));
    }
    let masks = if sdir.join("mask").is_dir() {
        list_images(&sdir.join("mask"))?
    } else {
        Vec::new()
    };
    let max_depth = read_optional_number(&sdir.join("max_depth.txt"))?;
    let mut views = Vec::new();
    for ((name, pose_path), (iname, intr_path)) in poses.iter().zip(&intr) {
        if name != iname {
            return Err(invalid(
                sdir,
                format!("pose `{name}.txt` pairs with intrinsics `{iname}.txt`: names must match"),
            ));
        }
        let c2w = matrix_txt::load(pose_path)?;
        matrix_txt::check_pose(&c2w, pose_path)?;
        let k = matrix_txt::load(intr_path)?;
        matrix_txt::check_intrinsics(&k, intr_path)?;
        let image = if images.is_empty() {
            None
        } else {
            Some(find_image(&sdir.join("rgb").join(name)).ok_or_else(|| {
                invalid(
                    &sdir.join("rgb"),
                    format!("no image named `{name}` for pose `{name}.txt`"),
                )
            })?)
        };
        let (width, height) = match (&image, size_hint) {
            (Some(p), _) => image_size(p)?,
            (None, Some(s)) => s,
            _ => (
                (2.0 * k[0][2]).round() as usize,
                (2.0 * k[1][2]).round() as usize,
            ),
        };
        let near = read_optional_number(&sdir.join("min_depth").join(format!("{name}.txt")))?;
        let mut k = k;
        for r in k.iter_mut().take(2) {
            for c in r.iter_mut().take(3) {
                *c /= f as f64;
            }
        }
        let (width, height) = (width / f, height / f);
        views.push(View {
            name: name.clone(),
            image,
            mask: if masks.is_empty() {
                None
            } else {
                find_image(&sdir.join("mask").join(name))
            },
            width,
            height,
            intrinsics: k,
            c2w,
            near,
            far: max_depth,
            distortion: None,
        });
    }
    Ok(views)
}

fn mat_text(m: &[[f64; 4]; 4]) -> String {
    m.iter()
        .map(|r| {
            r.iter()
                .map(|v| format!("{v:.17e}"))
                .collect::<Vec<_>>()
                .join(" ")
        })
        .collect::<Vec<_>>()
        .join("\n")
        + "\n"
}

/// Loads an RGB(A) image as linear [0, 1] floats, compositing alpha over `background`. Decoded
/// within the pixel budget ([`crate::image_io::read_image`]) and converted without an f32 RGBA
/// copy: each 8- or 16-bit sample goes through a table of the image crate's own conversion
/// (`to_rgba32f`) for the image's colour type, so the values are the same bit for bit.
pub fn load_rgb(
    path: &Path,
    background: [f32; 3],
) -> Result<(usize, usize, Vec<[f32; 3]>), DatasetError> {
    use crate::image_io::ImageError;
    use image::DynamicImage as D;
    let img = crate::image_io::read_image(path).map_err(|e| match e {
        ImageError::OverBudget {
            width,
            height,
            pixels,
            budget,
        } => DatasetError::OverImageBudget {
            path: path.into(),
            what: format!("the image is {width}x{height},"),
            pixels,
            budget,
        },
        ImageError::Read(why) => invalid(path, why),
    })?;
    let (w, h) = (img.width() as usize, img.height() as usize);
    let composite = |p: [f32; 4]| {
        let a = p[3];
        [0, 1, 2].map(|c| p[c] * a + background[c] * (1.0 - a))
    };
    // Per channel: the table's entry of that channel's sample.
    let pick = |t: &[[f32; 4]], s: [usize; 4]| [t[s[0]][0], t[s[1]][1], t[s[2]][2], t[s[3]][3]];
    let px: Vec<[f32; 3]> = match &img {
        D::ImageLuma8(_) | D::ImageLumaA8(_) | D::ImageRgb8(_) | D::ImageRgba8(_) => {
            let t = sample_table(&img, 256);
            img.into_rgba8()
                .pixels()
                .map(|p| composite(pick(&t, p.0.map(usize::from))))
                .collect()
        }
        D::ImageLuma16(_) | D::ImageLumaA16(_) | D::ImageRgb16(_) | D::ImageRgba16(_) => {
            let t = sample_table(&img, 65536);
            img.into_rgba16()
                .pixels()
                .map(|p| composite(pick(&t, p.0.map(usize::from))))
                .collect()
        }
        _ => img.to_rgba32f().pixels().map(|p| composite(p.0)).collect(),
    };
    Ok((w, h, px))
}

/// `to_rgba32f` of every sample value `0..n` in `like`'s colour type: a row whose pixel `i`
/// has every channel `i`, converted (entry `i`: what channel c of a pixel with sample `i` in
/// channel c becomes; the alpha of a type without alpha at the top value).
fn sample_table(like: &image::DynamicImage, n: u32) -> Vec<[f32; 4]> {
    use image::DynamicImage as D;
    use image::{ImageBuffer, Luma, LumaA, Rgb, Rgba};
    let (b, s) = (|i: u32| i as u8, |i: u32| i as u16);
    let row: D = match like {
        D::ImageLuma8(_) => ImageBuffer::from_fn(n, 1, |i, _| Luma([b(i)])).into(),
        D::ImageLumaA8(_) => ImageBuffer::from_fn(n, 1, |i, _| LumaA([b(i); 2])).into(),
        D::ImageRgb8(_) => ImageBuffer::from_fn(n, 1, |i, _| Rgb([b(i); 3])).into(),
        D::ImageRgba8(_) => ImageBuffer::from_fn(n, 1, |i, _| Rgba([b(i); 4])).into(),
        D::ImageLuma16(_) => ImageBuffer::from_fn(n, 1, |i, _| Luma([s(i)])).into(),
        D::ImageLumaA16(_) => ImageBuffer::from_fn(n, 1, |i, _| LumaA([s(i); 2])).into(),
        D::ImageRgb16(_) => ImageBuffer::from_fn(n, 1, |i, _| Rgb([s(i); 3])).into(),
        _ => ImageBuffer::from_fn(n, 1, |i, _| Rgba([s(i); 4])).into(),
    };
    row.to_rgba32f().pixels().map(|p| p.0).collect()
}

/// Removes lens distortion: output pixel (u, v) samples the source at the distorted position of
/// its ideal ray (bilinear), same intrinsics.
pub fn undistort(
    w: usize,
    h: usize,
    px: &[[f32; 3]],
    k: &[[f64; 4]; 4],
    d: &super::Distortion,
) -> Vec<[f32; 3]> {
    let (fx, fy, cx, cy) = (k[0][0], k[1][1], k[0][2], k[1][2]);
    let sample = |x: f64, y: f64| -> [f32; 3] {
        let (x, y) = (
            (x - 0.5).clamp(0.0, (w - 1) as f64),
            (y - 0.5).clamp(0.0, (h - 1) as f64),
        );
        let (x0, y0) = (x.floor() as usize, y.floor() as usize);
        let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
        let (tx, ty) = ((x - x0 as f64) as f32, (y - y0 as f64) as f32);
        let g = |xx: usize, yy: usize| px[yy * w + xx];
        [0, 1, 2].map(|c| {
            (g(x0, y0)[c] * (1.0 - tx) + g(x1, y0)[c] * tx) * (1.0 - ty)
                + (g(x0, y1)[c] * (1.0 - tx) + g(x1, y1)[c] * tx) * ty
        })
    };
    let mut out = Vec::with_capacity(w * h);
    for v in 0..h {
        for u in 0..w {
            let (xn, yn) = ((u as f64 + 0.5 - cx) / fx, (v as f64 + 0.5 - cy) / fy);
            let (xd, yd) = d.apply(xn, yn);
            out.push(sample(xd * fx + cx, yd * fy + cy));
        }
    }
    out
}

/// Area downscale by an integer factor.
pub fn downscale(w: usize, h: usize, px: &[[f32; 3]], f: usize) -> (usize, usize, Vec<[f32; 3]>) {
    if f <= 1 {
        return (w, h, px.to_vec());
    }
    let (nw, nh) = (w / f, h / f);
    let mut out = vec![[0f32; 3]; nw * nh];
    for y in 0..nh {
        for x in 0..nw {
            let mut acc = [0f32; 3];
            for dy in 0..f {
                for dx in 0..f {
                    let p = px[(y * f + dy) * w + x * f + dx];
                    for c in 0..3 {
                        acc[c] += p[c];
                    }
                }
            }
            out[y * nw + x] = acc.map(|a| a / (f * f) as f32);
        }
    }
    (nw, nh, out)
}

fn write_png(path: &Path, w: usize, h: usize, px: &[[f32; 3]]) -> Result<(), DatasetError> {
    let rgb: Vec<[f64; 3]> = px.iter().map(|p| p.map(f64::from)).collect();
    crate::image_io::write_png(path, w, h, &rgb).map_err(|cause| DatasetError::Io {
        path: path.into(),
        cause,
    })
}

fn write_text(path: &Path, text: &str) -> Result<(), DatasetError> {
    crate::io::write_atomic(path, text.as_bytes()).map_err(|cause| DatasetError::Io {
        path: path.into(),
        cause,
    })
}

/// Writes `ds` as a NeRF++ layout under `out` (images as PNG: alpha composited on `background`,
/// lens distortion removed, downscaled so the image matches the view's size) and `scene.json`.
pub fn write(
    ds: &Dataset,
    out: &Path,
    background: [f32; 3],
    progress: &dyn Fn(usize, usize),
) -> Result<(), DatasetError> {
    let total: usize = ds.splits.values().map(Vec::len).sum();
    let mut done = 0;
    let mut split_info = BTreeMap::new();
    for (split, views) in &ds.splits {
        let Some(first) = views.first() else {
            continue; // an empty split is not written (readers refuse one)
        };
        let sdir = out.join(split);
        for sub in ["pose", "intrinsics"] {
            std::fs::create_dir_all(sdir.join(sub)).map_err(|cause| DatasetError::Io {
                path: sdir.join(sub),
                cause,
            })?;
        }
        for v in views {
            // Names reach here reduced (`Dataset::assign_names`); a caller that built its
            // own views gets an error rather than a file outside `out`.
            crate::scene::names::check(&v.name, out)?;
            write_text(
                &sdir.join("pose").join(format!("{}.txt", v.name)),
                &mat_text(&v.c2w),
            )?;
            write_text(
                &sdir.join("intrinsics").join(format!("{}.txt", v.name)),
                &mat_text(&v.intrinsics),
            )?;
            if let Some(near) = v.near {
                std::fs::create_dir_all(sdir.join("min_depth")).map_err(|cause| {
                    DatasetError::Io {
                        path: sdir.join("min_depth"),
                        cause,
                    }
                })?;
                write_text(
                    &sdir.join("min_depth").join(format!("{}.txt", v.name)),
                    &format!("{near:.17e}\n"),
                )?;
            }
            for (sub, src) in [("rgb", &v.image), ("mask", &v.mask)] {
                let Some(src) = src else { continue };
                std::fs::create_dir_all(sdir.join(sub)).map_err(|cause| DatasetError::Io {
                    path: sdir.join(sub),
                    cause,
                })?;
                let dest = sdir.join(sub).join(format!("{}.png", v.name));
                if std::fs::canonicalize(src)
                    .ok()
                    .is_some_and(|s| std::fs::canonicalize(&dest).ok() == Some(s))
                {
                    continue; // already in place (the built-in scene writes its own images)
                }
                let (w, h, mut px) =
                    load_rgb(src, if sub == "mask" { [0.0; 3] } else { background })?;
                if let Some(d) = v.distortion.filter(|d| !d.is_zero()) {
                    // The view's intrinsics are for its (possibly downscaled) size; undistort at source size.
                    let s = w as f64 / v.width as f64;
                    let mut k = v.intrinsics;
                    for r in k.iter_mut().take(2) {
                        for c in r.iter_mut().take(3) {
                            *c *= s;
                        }
                    }
                    px = undistort(w, h, &px, &k, &d);
                }
                let factor = w / v.width.max(1);
                let (nw, nh, px) = downscale(w, h, &px, factor.max(1));
                if (nw, nh) != (v.width, v.height) {
                    return Err(invalid(src, format!("image is {w}x{h}; cannot produce the view's {}x{} by an integer downscale", v.width, v.height)));
                }
                write_png(&sdir.join(sub).join(format!("{}.png", v.name)), nw, nh, &px)?;
            }
            done += 1;
            progress(done, total);
        }
        if let Some(far) = views.iter().filter_map(|v| v.far).reduce(f64::max) {
            write_text(&sdir.join("max_depth.txt"), &format!("{far:.17e}\n"))?;
        }
        split_info.insert(split.clone(), json!({"views": views.len(), "size": [first.width, first.height], "images": first.image.is_some()}));
    }
    let scene = json!({
        "nerfpp_layout": 1,
        "provenance": ds.provenance,
        "transform": ds.transform,
        "transform_doc": "normalised = scale * (original + translate)",
        "splits": split_info,
        "warnings": ds.warnings,
        "view_names": ds.view_names,
    });
    write_text(
        &out.join("scene.json"),
        &serde_json::to_string_pretty(&scene).expect("scene.json serialises"),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// What `load_rgb` computed before it converted through tables: `to_rgba32f`, composited.
    fn through_f32(path: &Path, bg: [f32; 3]) -> Vec<[f32; 3]> {
        image::open(path)
            .unwrap()
            .to_rgba32f()
            .pixels()
            .map(|p| [0, 1, 2].map(|c| p[c] * p[3] + bg[c] * (1.0 - p[3])))
            .collect()
    }

    #[test]
    fn images_load_bit_for_bit_as_through_an_f32_copy() {
        let dir = std::env::temp_dir().join(format!("nerfpp-load-rgb-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let bg = [0.2, 0.7, 1.0];
        let v = |x: u32, y: u32, c: u32| ((x * 37 + y * 101 + c * 53) % 256) as u8;
        let w16 = |x: u32, y: u32, c: u32| ((x * 7919 + y * 104729 + c * 15485863) % 65536) as u16;
        let images: Vec<(&str, image::DynamicImage)> = vec![
            (
                "rgba8.png",
                image::RgbaImage::from_fn(23, 17, |x, y| {
                    image::Rgba([0, 1, 2, 3].map(|c| v(x, y, c)))
                })
                .into(),
            ),
            (
                "rgb8.png",
                image::RgbImage::from_fn(23, 17, |x, y| image::Rgb([0, 1, 2].map(|c| v(x, y, c))))
                    .into(),
            ),
            (
                "luma8.png",
                image::GrayImage::from_fn(23, 17, |x, y| image::Luma([v(x, y, 0)])).into(),
            ),
            (
                "lumaa8.png",
                image::GrayAlphaImage::from_fn(23, 17, |x, y| {
                    image::LumaA([v(x, y, 0), v(x, y, 3)])
                })
                .into(),
            ),
            (
                "rgba16.png",
                image::ImageBuffer::<image::Rgba<u16>, _>::from_fn(23, 17, |x, y| {
                    image::Rgba([0, 1, 2, 3].map(|c| w16(x, y, c)))
                })
                .into(),
            ),
            (
                "luma16.png",
                image::ImageBuffer::<image::Luma<u16>, _>::from_fn(23, 17, |x, y| {
                    image::Luma([w16(x, y, 0)])
                })
                .into(),
            ),
        ];
        for (name, img) in images {
            let p = dir.join(name);
            img.save(&p).unwrap();
            let (w, h, px) = load_rgb(&p, bg).unwrap();
            assert_eq!((w, h), (23, 17));
            let want = through_f32(&p, bg);
            assert!(
                px.iter()
                    .flatten()
                    .map(|x| x.to_bits())
                    .eq(want.iter().flatten().map(|x| x.to_bits())),
                "{name}: not bit-identical"
            );
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}
