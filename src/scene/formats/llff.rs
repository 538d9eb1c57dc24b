//! LLFF `poses_bounds.npy`: N x 17 (f64 or f32) rows pairing with the sorted image names; each
//! row is a row-major 3x5 `[R | t | (h, w, f)]` with R's columns in the LLFF order [down, right,
//! back], then near and far. OpenCV camera-to-world = LLFF columns [1, 0, −2]. Images come from
//! `images/` (or `images_{factor}/` with `--downscale`); masks from `masks/` (same name, or
//! `NAME_mask.*`). Split: every 8th view (sorted index % 8 == 0) is a test view.

use std::path::Path;

use super::{find_image, image_size, list_images, ReadOptions};
use crate::scene::dataset::{invalid, Dataset, DatasetError, View};
use crate::scene::geometry::pinhole;

/// Checks the .npy preamble's header length against the file before the reader allocates it.
fn check_npy_sizes(bytes: &[u8]) -> Result<(), String> {
    if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
        return Err("no .npy magic".into());
    }
    let (len, start) = match bytes[6] {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 | 3 if bytes.len() >= 12 => (
            u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
            12,
        ),
        v => return Err(format!("version {v} is not 1, 2 or 3")),
    };
    if start + len > bytes.len() {
        return Err(format!(
            "header of {len} bytes, the file has {}",
            bytes.len()
        ));
    }
    Ok(())
}

fn read_npy(path: &Path) -> Result<(Vec<u64>, Vec<f64>), DatasetError> {
    let bytes = super::read_binary(path)?;
    check_npy_sizes(&bytes).map_err(|e| invalid(path, format!("not a .npy file: {e}")))?;
    let npy = npyz::NpyFile::new(&bytes[..])
        .map_err(|e| invalid(path, format!("not a .npy file: {e}")))?;
    let shape = npy.shape().to_vec();
    let dtype = npy.dtype();
    let fortran = npy.order() == npyz::Order::Fortran;
    if fortran && shape.len() > 2 {
        return Err(invalid(
            path,
            format!("a Fortran-order array of shape {shape:?}: only 1-D and 2-D ones are read (save it with numpy's default C order)"),
        ));
    }
    // The data the header promises must be in the file before anything is allocated for it.
    let count = shape
        .iter()
        .try_fold(1u64, |a, &d| a.checked_mul(d))
        .ok_or_else(|| invalid(path, format!("shape {shape:?} overflows")))?;
    let item = match &dtype {
        npyz::DType::Plain(t) => t.num_bytes().unwrap_or(0) as u64,
        _ => 0,
    };
    if count.saturating_mul(item) > bytes.len() as u64 {
        return Err(invalid(
            path,
            format!(
                "shape {shape:?} needs {} bytes, the file has {}",
                count.saturating_mul(item),
                bytes.len()
            ),
        ));
    }
    let data: Vec<f64> = match &dtype {
        npyz::DType::Plain(t) if t.to_string().ends_with("f8") => npy
            .into_vec::<f64>()
            .map_err(|e| invalid(path, e.to_string()))?,
        npyz::DType::Plain(t) if t.to_string().ends_with("f4") => npy
            .into_vec::<f32>()
            .map_err(|e| invalid(path, e.to_string()))?
            .into_iter()
            .map(f64::from)
            .collect(),
        other => {
            return Err(invalid(
                path,
                format!("dtype {other:?}: expected float32 or float64"),
            ))
        }
    };
    Ok((shape.clone(), c_order(&shape, data, fortran)))
}

/// The elements of a 2-D array in row-major (C) order: a Fortran-order file holds them
/// column by column.
fn c_order(shape: &[u64], data: Vec<f64>, fortran: bool) -> Vec<f64> {
    match (fortran, shape) {
        (true, &[rows, cols]) => {
            let (r, c) = (rows as usize, cols as usize);
            (0..r * c).map(|k| data[(k % c) * r + k / c]).collect()
        }
        _ => data,
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn fortran_order_is_read_transposed_back() {
        // [[1, 2, 3], [4, 5, 6]] stored column by column.
        let f = vec![1.0, 4.0, 2.0, 5.0, 3.0, 6.0];
        assert_eq!(
            super::c_order(&[2, 3], f, true),
            [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
        );
        let c = vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
        assert_eq!(super::c_order(&[2, 3], c.clone(), false), c);
    }
}

pub fn read(src: &Path, opts: &ReadOptions) -> Result<Dataset, DatasetError> {
    let (dir, npy) = if src.is_file() {
        (
            src.parent().unwrap_or(Path::new(".")).to_path_buf(),
            src.to_path_buf(),
        )
    } else {
        (src.to_path_buf(), src.join("poses_bounds.npy"))
    };
    let (shape, data) = read_npy(&npy)?;
    if shape.len() != 2 || shape[1] != 17 {
        return Err(invalid(
            &npy,
            format!("shape {shape:?}: expected N x 17 (3x5 pose + near, far per row)"),
        ));
    }
    if let Some(i) = data.iter().position(|v| !v.is_finite()) {
        return Err(invalid(
            &npy,
            format!("row {}, column {}: not finite", i / 17, i % 17),
        ));
    }
    let f = opts.downscale.max(1);
    let scaled = dir.join(format!("images_{f}"));
    let (img_dir, pre_scaled) = if f > 1 && scaled.is_dir() {
        (scaled, true)
    } else {
        (dir.join("images"), false)
    };
    let images = list_images(&img_dir)?;
    let n = shape[0] as usize;
    if images.len() != n {
        return Err(invalid(
            &npy,
            format!(
                "{n} poses but {} images in {}",
                images.len(),
                img_dir.display()
            ),
        ));
    }
    let mut views = Vec::with_capacity(n);
    for (i, image) in images.into_iter().enumerate() {
        let r = &data[i * 17..(i + 1) * 17];
        let m = |row: usize, col: usize| r[row * 5 + col];
        let (h, w, focal) = (m(0, 4), m(1, 4), m(2, 4));
        if !([h, w, focal].iter().all(|v| v.is_finite() && *v > 0.0)) {
            return Err(invalid(
                &npy,
                format!("row {i}: hwf {h} {w} {focal}: height, width and focal length must be positive and finite (a degenerate camera)"),
            ));
        }
        let (iw, ih) = image_size(&image)?;
        // hwf describe the full-resolution images; scale to the files at hand.
        let s = iw as f64 / w;
        if (ih as f64 / h - s).abs() > 1e-3 * s.max(1.0) {
            return Err(invalid(
                &npy,
                format!(
                    "row {i}: hwf {h}x{w} does not match the aspect of {} ({iw}x{ih})",
                    image.display()
                ),
            ));
        }
        let mut c2w = crate::scene::geometry::IDENTITY;
        for row in 0..3 {
            c2w[row][0] = m(row, 1);
            c2w[row][1] = m(row, 0);
            c2w[row][2] = -m(row, 2);
            c2w[row][3] = m(row, 3);
        }
        let extra = if pre_scaled { 1 } else { f };
        let (vw, vh) = (iw / extra, ih / extra);
        let fs = focal * s / extra as f64;
        let name = image
            .file_stem()
            .map(|s| s.to_string_lossy().to_string())
            .unwrap_or_default();
        // The file's whole name (`a.png` and `a.jpg` stay two views): `formats::read` reduces
        // it to a safe, unique stem.
        let file_name = image
            .file_name()
            .map(|s| s.to_string_lossy().to_string())
            .unwrap_or_default();
        let mask = ["masks", "mask"].iter().find_map(|md| {
            find_image(&dir.join(md).join(&name))
                .or_else(|| find_image(&dir.join(md).join(format!("{name}_mask"))))
        });
        views.push(View {
            name: file_name,
            image: Some(image),
            mask,
            width: vw,
            height: vh,
            intrinsics: pinhole(fs, fs, vw as f64 / 2.0, vh as f64 / 2.0),
            c2w,
            // LLFF near/far bounds are in capture units and the official NeRF++ conversion does
            // not use them; nerfpp's default near bound applies.
            near: None,
            far: None,
            distortion: None,
        });
    }
    let mut ds = Dataset {
        splits: super::split_every_8th(views),
        ..Default::default()
    };
    ds.provenance.insert(
        "split_rule".into(),
        "test = sorted index % 8 == 0 (the official LLFF hold-out)".into(),
    );
    Ok(ds)
}
