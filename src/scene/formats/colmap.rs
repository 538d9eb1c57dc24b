//! COLMAP sparse models, text (`cameras.txt`, `images.txt`) and binary (`cameras.bin`,
//! `images.bin`), in `DIR`, `DIR/sparse/0` or `DIR/sparse`. Images store world-to-camera
//! (`qvec` = w, x, y, z; `tvec`) in OpenCV axes. Camera models: SIMPLE_PINHOLE, PINHOLE, and
//! SIMPLE_RADIAL, RADIAL, OPENCV (their distortion is removed when images are written); the
//! others are rejected naming the model. Images from `DIR/images/`. Split: every 8th (sorted name).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use super::{find_image, read_text, Distortion, ReadOptions};
use crate::scene::dataset::{invalid, Dataset, DatasetError, View};
use crate::scene::geometry::{pinhole, quat_to_rot, rigid_inverse, IDENTITY};

struct Cam {
    width: usize,
    height: usize,
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    distortion: Distortion,
}

const MODELS: [(&str, usize); 11] = [
    ("SIMPLE_PINHOLE", 3),
    ("PINHOLE", 4),
    ("SIMPLE_RADIAL", 4),
    ("RADIAL", 5),
    ("OPENCV", 8),
    ("OPENCV_FISHEYE", 8),
    ("FULL_OPENCV", 12),
    ("FOV", 5),
    ("SIMPLE_RADIAL_FISHEYE", 4),
    ("RADIAL_FISHEYE", 5),
    ("THIN_PRISM_FISHEYE", 12),
];

fn make_cam(
    path: &Path,
    id: i64,
    model: &str,
    width: usize,
    height: usize,
    p: &[f64],
) -> Result<Cam, DatasetError> {
    let z = Distortion {
        k1: 0.0,
        k2: 0.0,
        p1: 0.0,
        p2: 0.0,
    };
    let need = MODELS
        .iter()
        .find(|(m, _)| *m == model)
        .map(|(_, n)| *n)
        .ok_or_else(|| invalid(path, format!("camera {id}: unknown model `{model}`")))?;
    if p.len() != need {
        return Err(invalid(
            path,
            format!(
                "camera {id}: model {model} takes {need} parameters, found {}",
                p.len()
            ),
        ));
    }
    let cam = |fx, fy, cx, cy, distortion| Cam {
        width,
        height,
        fx,
        fy,
        cx,
        cy,
        distortion,
    };
    Ok(match model {
        "SIMPLE_PINHOLE" => cam(p[0], p[0], p[1], p[2], z),
        "PINHOLE" => cam(p[0], p[1], p[2], p[3], z),
        "SIMPLE_RADIAL" => cam(p[0], p[0], p[1], p[2], Distortion { k1: p[3], ..z }),
        "RADIAL" => cam(p[0], p[0], p[1], p[2], Distortion { k1: p[3], k2: p[4], ..z }),
        "OPENCV" => cam(p[0], p[1], p[2], p[3], Distortion { k1: p[4], k2: p[5], p1: p[6], p2: p[7] }),
        other => return Err(invalid(path, format!("camera {id}: model {other} is not supported (use SIMPLE_PINHOLE, PINHOLE, SIMPLE_RADIAL, RADIAL or OPENCV, or undistort with `colmap image_undistorter`)"))),
    })
}

struct Img {
    name: String,
    q: [f64; 4],
    t: [f64; 3],
    camera: i64,
}

fn parse_text(dir: &Path) -> Result<(HashMap<i64, Cam>, Vec<Img>), DatasetError> {
    let cp = dir.join("cameras.txt");
    let mut cams = HashMap::new();
    for (ln, line) in read_text(&cp)?.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let w: Vec<&str> = line.split_whitespace().collect();
        let bad = |what: &str| invalid(&cp, format!("line {}: {what}", ln + 1));
        if w.len() < 4 {
            return Err(bad("expected `CAMERA_ID MODEL WIDTH HEIGHT PARAMS...`"));
        }
        let id: i64 = w[0]
            .parse()
            .map_err(|_| bad("camera id is not an integer"))?;
        let (width, height): (usize, usize) = (
            w[2].parse().map_err(|_| bad("width is not an integer"))?,
            w[3].parse().map_err(|_| bad("height is not an integer"))?,
        );
        let params: Vec<f64> = w[4..]
            .iter()
            .map(|x| x.parse::<f64>().ok().filter(|v| v.is_finite()))
            .collect::<Option<_>>()
            .ok_or_else(|| bad("a parameter is not a finite number"))?;
        cams.insert(id, make_cam(&cp, id, w[1], width, height, &params)?);
    }
    let ip = dir.join("images.txt");
    let mut imgs = Vec::new();
    let text = read_text(&ip)?;
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim_start().starts_with('#'));
    while let Some((ln, line)) = lines.next() {
        if line.trim().is_empty() {
            continue;
        }
        let w: Vec<&str> = line.split_whitespace().collect();
        let bad = |what: &str| invalid(&ip, format!("line {}: {what}", ln + 1));
        if w.len() < 10 {
            return Err(bad(
                "expected `IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME`",
            ));
        }
        let nums: Vec<f64> = w[1..8]
            .iter()
            .map(|x| x.parse::<f64>().ok().filter(|v| v.is_finite()))
            .collect::<Option<_>>()
            .ok_or_else(|| bad("a pose value is not a finite number"))?;
        let camera: i64 = w[8]
            .parse()
            .map_err(|_| bad("camera id is not an integer"))?;
        let name = w[9..].join(" ");
        // Each image line is followed by its POINTS2D line (`X Y POINT3D_ID` triples; empty
        // for an image without points): checked, so that a file without them is an error,
        // not every second image taken for a points line.
        match lines.next() {
            None => {
                return Err(bad(&format!(
                    "image `{name}` has no POINTS2D line after it (COLMAP writes one per image, empty if it has no points)"
                )))
            }
            Some((pl, points)) => {
                let t: Vec<&str> = points.split_whitespace().collect();
                let numeric = t.iter().all(|x| x.parse::<f64>().is_ok());
                if t.len() % 3 != 0 || !numeric {
                    return Err(invalid(
                        &ip,
                        format!(
                            "line {}: expected the POINTS2D line of image `{name}` (line {}): `X Y POINT3D_ID` triples, or an empty line; every image line must be followed by its POINTS2D line",
                            pl + 1,
                            ln + 1
                        ),
                    ));
                }
            }
        }
        imgs.push(Img {
            name,
            q: [nums[0], nums[1], nums[2], nums[3]],
            t: [nums[4], nums[5], nums[6]],
            camera,
        });
    }
    Ok((cams, imgs))
}

struct Reader<'a> {
    b: &'a [u8],
    at: usize,
    path: &'a Path,
}

impl Reader<'_> {
    fn take(&mut self, n: usize) -> Result<&[u8], DatasetError> {
        // A count read from the file can be anything: the end is computed without overflow.
        let s = self
            .at
            .checked_add(n)
            .and_then(|end| self.b.get(self.at..end))
            .ok_or_else(|| invalid(self.path, format!("truncated at byte {}", self.at)))?;
        self.at += n;
        Ok(s)
    }
    fn u64(&mut self) -> Result<u64, DatasetError> {
        Ok(u64::from_le_bytes(
            // take(8) returned 8 bytes.
            self.take(8)?.try_into().expect("8 bytes"),
        ))
    }
    fn i32(&mut self) -> Result<i32, DatasetError> {
        Ok(i32::from_le_bytes(
            self.take(4)?.try_into().expect("4 bytes"),
        ))
    }
    fn f64(&mut self) -> Result<f64, DatasetError> {
        let v = f64::from_le_bytes(self.take(8)?.try_into().expect("8 bytes"));
        if !v.is_finite() {
            return Err(invalid(
                self.path,
                format!("non-finite value at byte {}", self.at - 8),
            ));
        }
        Ok(v)
    }
}

fn parse_binary(dir: &Path) -> Result<(HashMap<i64, Cam>, Vec<Img>), DatasetError> {
    let cp = dir.join("cameras.bin");
    let bytes = super::read_binary(&cp)?;
    let mut r = Reader {
        b: &bytes,
        at: 0,
        path: &cp,
    };
    let mut cams = HashMap::new();
    for _ in 0..r.u64()? {
        let id = r.i32()? as i64;
        let model_id = r.i32()?;
        let (model, n) = *MODELS
            .get(model_id as usize)
            .ok_or_else(|| invalid(&cp, format!("camera {id}: unknown model id {model_id}")))?;
        let (width, height) = (r.u64()? as usize, r.u64()? as usize);
        let params: Vec<f64> = (0..n).map(|_| r.f64()).collect::<Result<_, _>>()?;
        cams.insert(id, make_cam(&cp, id, model, width, height, &params)?);
    }
    let ip = dir.join("images.bin");
    let bytes = super::read_binary(&ip)?;
    let mut r = Reader {
        b: &bytes,
        at: 0,
        path: &ip,
    };
    let mut imgs = Vec::new();
    for _ in 0..r.u64()? {
        let _id = r.i32()?;
        let q = [r.f64()?, r.f64()?, r.f64()?, r.f64()?];
        let t = [r.f64()?, r.f64()?, r.f64()?];
        let camera = r.i32()? as i64;
        let mut name = Vec::new();
        loop {
            let c = r.take(1)?[0];
            if c == 0 {
                break;
            }
            name.push(c);
        }
        let n2d = r.u64()? as usize;
        r.take(
            n2d.checked_mul(24)
                .ok_or_else(|| invalid(&ip, "corrupt point count"))?,
        )?;
        imgs.push(Img {
            name: String::from_utf8_lossy(&name).into_owned(),
            q,
            t,
            camera,
        });
    }
    Ok((cams, imgs))
}

pub fn read(src: &Path, opts: &ReadOptions) -> Result<Dataset, DatasetError> {
    let model_dir: PathBuf = [src.to_path_buf(), src.join("sparse/0"), src.join("sparse")]
        .into_iter()
        .find(|d| d.join("cameras.txt").is_file() || d.join("cameras.bin").is_file())
        .ok_or_else(|| {
            invalid(
                src,
                "no COLMAP cameras.txt / cameras.bin found (looked in ., sparse/0, sparse)",
            )
        })?;
    let (cams, mut imgs) = if model_dir.join("cameras.txt").is_file() {
        parse_text(&model_dir)?
    } else {
        parse_binary(&model_dir)?
    };
    imgs.sort_by(|a, b| a.name.cmp(&b.name));
    let image_dir = [
        src.join("images"),
        model_dir.join("images"),
        src.to_path_buf(),
    ]
    .into_iter()
    .find(|d| d.is_dir())
    .unwrap_or_else(|| src.join("images"));
    let f = opts.downscale.max(1);
    let mut views = Vec::new();
    for img in imgs {
        let cam = cams.get(&img.camera).ok_or_else(|| {
            invalid(
                &model_dir,
                format!(
                    "image `{}` uses camera {}, which is not defined",
                    img.name, img.camera
                ),
            )
        })?;
        let r = quat_to_rot(img.q);
        let mut w2c = IDENTITY;
        for i in 0..3 {
            w2c[i][..3].copy_from_slice(&r[i]);
            w2c[i][3] = img.t[i];
        }
        let image = find_image(&super::inside(
            &image_dir,
            &img.name,
            &model_dir,
            &format!("image `{}`", img.name),
        )?);
        let s = f as f64;
        views.push(View {
            // The name as the file has it: `formats::read` reduces it to a safe, unique stem.
            name: img.name.clone(),
            image,
            mask: None,
            width: cam.width / f,
            height: cam.height / f,
            intrinsics: pinhole(cam.fx / s, cam.fy / s, cam.cx / s, cam.cy / s),
            c2w: rigid_inverse(&w2c),
            near: None,
            far: None,
            distortion: (!cam.distortion.is_zero()).then_some(cam.distortion),
        });
    }
    Ok(Dataset {
        splits: super::split_every_8th(views),
        ..Default::default()
    })
}
