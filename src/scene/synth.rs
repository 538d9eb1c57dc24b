//! The built-in scene (`nerfpp synth`): a procedurally defined 360° unbounded scene rendered by
//! exact ray tracing, no files needed. Inside the unit sphere: a textured ball (radius 0.18) on a
//! textured pedestal ball. Outside: a ring of eight pillars (balls of radius 0.6) at distance 3,
//! four large balls (radius 6) at distance 30, and a sky sphere of radius 1000 — so the background
//! volume really spans 1/r ∈ (0, 1/3]. Cameras on a ring inside the sphere look at the object.
//! Ground truth beside each image: z-depth (`depth/*.pfm`, camera-frame z) and the foreground mask
//! (`mask/*.png`, 1 where the first hit lies inside the unit sphere). Deterministic for a given
//! seed and resolution.

use std::f64::consts::PI;
use std::path::Path;

use super::dataset::{Dataset, DatasetError, View};
use super::geometry::{pinhole, Mat4};
use crate::model::SplitMix64;

/// What to generate.
#[derive(Clone, Debug)]
pub struct SynthOptions {
    pub width: usize,
    pub height: usize,
    pub n_train: usize,
    pub n_test: usize,
    pub n_path: usize,
    pub seed: u64,
}

impl Default for SynthOptions {
    fn default() -> Self {
        Self {
            width: 64,
            height: 48,
            n_train: 32,
            n_test: 8,
            n_path: 24,
            seed: 0,
        }
    }
}

struct Ball {
    centre: [f64; 3],
    radius: f64,
    kind: u8,
}

/// The scene's geometry (world units; the unit sphere is NeRF++'s foreground).
fn balls() -> Vec<Ball> {
    let mut v = vec![
        Ball {
            centre: [0.0, 0.0, 0.0],
            radius: 0.18,
            kind: 0,
        },
        Ball {
            centre: [0.0, 0.28, 0.0],
            radius: 0.1,
            kind: 1,
        },
    ];
    for i in 0..8 {
        let a = i as f64 * PI / 4.0 + 0.2;
        v.push(Ball {
            centre: [3.0 * a.cos(), 0.0, 3.0 * a.sin()],
            radius: 0.6,
            kind: 2,
        });
    }
    for i in 0..4 {
        let a = i as f64 * PI / 2.0 + 0.7;
        v.push(Ball {
            centre: [30.0 * a.cos(), -4.0, 30.0 * a.sin()],
            radius: 6.0,
            kind: 3,
        });
    }
    v
}

const SKY_RADIUS: f64 = 1000.0;

fn texture(kind: u8, n: [f64; 3], p: [f64; 3]) -> [f64; 3] {
    let (theta, phi) = (n[1].clamp(-1.0, 1.0).acos(), n[2].atan2(n[0]));
    let check = |a: f64, b: f64, f: f64| {
        if ((a * f).floor() + (b * f).floor()) as i64 % 2 == 0 {
            1.0
        } else {
            0.0
        }
    };
    match kind {
        0 => {
            let c = check(theta, phi, 8.0 / PI);
            [
                0.85 * c + 0.1,
                0.3 + 0.4 * (1.0 - c),
                0.2 + 0.6 * (0.5 + 0.5 * (3.0 * phi).sin()),
            ]
        }
        1 => [0.2, 0.6 + 0.3 * (6.0 * theta).cos().abs(), 0.3],
        2 => {
            let s = 0.5 + 0.5 * (p[1] * 8.0).sin();
            [0.3 + 0.5 * s, 0.3, 0.7 - 0.4 * s]
        }
        3 => [0.9, 0.8 * check(theta, phi, 4.0 / PI) + 0.1, 0.2],
        _ => {
            // Sky: gradient in elevation, soft bands in azimuth (OpenCV world: y down is "down").
            let up = (-n[1]).clamp(-1.0, 1.0);
            let band = 0.5 + 0.5 * (8.0 * phi).sin();
            [
                0.35 + 0.3 * up + 0.1 * band,
                0.5 + 0.3 * up,
                0.75 + 0.2 * up - 0.1 * band,
            ]
        }
    }
}

/// Exact first hit of the ray `o + t·d`: (colour, t, inside the unit sphere).
pub fn trace(o: [f64; 3], d: [f64; 3]) -> ([f64; 3], f64, bool) {
    let dot = |a: [f64; 3], b: [f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    let hit = |c: [f64; 3], r: f64, inside_ok: bool| -> Option<f64> {
        let oc = [o[0] - c[0], o[1] - c[1], o[2] - c[2]];
        let (a, b, cc) = (dot(d, d), dot(oc, d), dot(oc, oc) - r * r);
        let disc = b * b - a * cc;
        if disc < 0.0 {
            return None;
        }
        let sq = disc.sqrt();
        let t0 = (-b - sq) / a;
        let t1 = (-b + sq) / a;
        if t0 > 1e-9 {
            Some(t0)
        } else if inside_ok && t1 > 1e-9 {
            Some(t1)
        } else {
            None
        }
    };
    let mut best: Option<(f64, usize)> = None;
    let bs = balls();
    for (i, b) in bs.iter().enumerate() {
        if let Some(t) = hit(b.centre, b.radius, false) {
            if best.map(|(bt, _)| t < bt).unwrap_or(true) {
                best = Some((t, i));
            }
        }
    }
    let (t, kind, centre) = match best {
        Some((t, i)) => (t, bs[i].kind, bs[i].centre),
        None => (
            hit([0.0; 3], SKY_RADIUS, true).expect("every ray from inside leaves the sky sphere"),
            4,
            [0.0; 3],
        ),
    };
    let p = [o[0] + t * d[0], o[1] + t * d[1], o[2] + t * d[2]];
    let nl = ((p[0] - centre[0]).powi(2) + (p[1] - centre[1]).powi(2) + (p[2] - centre[2]).powi(2))
        .sqrt();
    let n = [
        (p[0] - centre[0]) / nl,
        (p[1] - centre[1]) / nl,
        (p[2] - centre[2]) / nl,
    ];
    let shade = if kind == 4 {
        1.0
    } else {
        0.55 + 0.45 * (-n[1] * 0.6 + n[0] * 0.3 - n[2] * 0.2).max(0.0)
    };
    let col = texture(kind, n, p).map(|c| (c * shade).clamp(0.0, 1.0));
    (col, t, dot(p, p) < 1.0)
}

/// A camera at `pos` looking at `target`, OpenCV axes, world "up" = −y.
pub fn look_at(pos: [f64; 3], target: [f64; 3]) -> Mat4 {
    super::geometry::look_at(pos, target, [0.0, -1.0, 0.0])
}

/// The cameras of the built-in scene (no images): train/test on a ring of radius ≈ 0.8 with a
/// seeded height jitter, camera_path an orbit of radius 0.7.
pub fn cameras(opts: &SynthOptions) -> Dataset {
    let mut rng = SplitMix64(opts.seed ^ 0x5EED);
    let f = 0.75 * opts.width as f64;
    let k = pinhole(f, f, opts.width as f64 / 2.0, opts.height as f64 / 2.0);
    let view = |name: String, pos: [f64; 3]| {
        View::without_image(
            name,
            opts.width,
            opts.height,
            k,
            look_at(pos, [0.0, 0.05, 0.0]),
        )
    };
    let n_ring = opts.n_train + opts.n_test;
    let (mut train, mut test) = (Vec::new(), Vec::new());
    for i in 0..n_ring {
        let a = 2.0 * PI * i as f64 / n_ring as f64;
        let h = -0.15 + 0.1 * (rng.next_f64() - 0.5);
        let r = 0.8 + 0.05 * (rng.next_f64() - 0.5);
        let v = view(format!("{i:04}"), [r * a.cos(), h, r * a.sin()]);
        // Every (n_ring / n_test)-th ring view is a test view.
        if opts.n_test > 0 && i % (n_ring / opts.n_test).max(1) == 0 && test.len() < opts.n_test {
            test.push(v)
        } else {
            train.push(v)
        }
    }
    let path = (0..opts.n_path).map(|i| {
        let a = 2.0 * PI * i as f64 / opts.n_path as f64 + 0.1;
        view(format!("{i:04}"), [0.7 * a.cos(), -0.1, 0.7 * a.sin()])
    });
    let mut ds = Dataset::default();
    // A split asked for with no views (`--test 0`) is left out, not written empty.
    for (name, views) in [
        ("train", train),
        ("test", test),
        ("camera_path", path.collect()),
    ] {
        if !views.is_empty() {
            ds.splits.insert(name.into(), views);
        }
    }
    ds.provenance.insert("format".into(), "synth".into());
    ds.provenance.insert(
        "synth".into(),
        format!(
            "nerfpp built-in scene, seed {}, {}x{}",
            opts.seed, opts.width, opts.height
        ),
    );
    ds
}

/// Renders one view exactly: (rgb, z-depth, foreground mask), row-major.
pub fn render_view(v: &View) -> (Vec<[f64; 3]>, Vec<f32>, Vec<bool>) {
    let cam = crate::rays::Camera {
        width: v.width,
        height: v.height,
        intrinsics: v.intrinsics,
        c2w: v.c2w,
    };
    let rays = cam.rays(0.0);
    let fwd = [v.c2w[0][2], v.c2w[1][2], v.c2w[2][2]];
    let (mut rgb, mut depth, mut mask) = (Vec::new(), Vec::new(), Vec::new());
    // Rays in f64 from the camera directly (the f32 rays of `Camera::rays` only give the order).
    for (i, _) in rays.origin.iter().enumerate() {
        let (u, vv) = ((i % v.width) as f64 + 0.5, (i / v.width) as f64 + 0.5);
        let k = &v.intrinsics;
        let yc = (vv - k[1][2]) / k[1][1];
        let xc = (u - k[0][2] - k[0][1] * yc) / k[0][0];
        let d = [0, 1, 2].map(|r| v.c2w[r][0] * xc + v.c2w[r][1] * yc + v.c2w[r][2]);
        let o = [v.c2w[0][3], v.c2w[1][3], v.c2w[2][3]];
        let (c, t, fg) = trace(o, d);
        rgb.push(c);
        depth.push((t * (d[0] * fwd[0] + d[1] * fwd[1] + d[2] * fwd[2])) as f32);
        mask.push(fg);
    }
    (rgb, depth, mask)
}

/// Writes a PFM float image (one channel), bottom row first as the format requires.
pub fn write_pfm(path: &Path, w: usize, h: usize, data: &[f32]) -> std::io::Result<()> {
    let mut bytes = format!("Pf\n{w} {h}\n-1\n").into_bytes();
    for row in (0..h).rev() {
        for x in 0..w {
            bytes.extend_from_slice(&data[row * w + x].to_le_bytes());
        }
    }
    crate::io::write_atomic(path, &bytes)
}

/// Generates the scene under `out` as a NeRF++ layout with ground truth.
pub fn write(
    opts: &SynthOptions,
    out: &Path,
    progress: &dyn Fn(usize, usize),
) -> Result<Dataset, DatasetError> {
    let mut ds = cameras(opts);
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |cause| DatasetError::Io {
            path: path.clone(),
            cause,
        }
    };
    let total: usize = ds
        .splits
        .iter()
        .filter(|(s, _)| *s != "camera_path")
        .map(|(_, v)| v.len())
        .sum();
    let mut done = 0;
    for (split, views) in ds.splits.iter_mut() {
        if split == "camera_path" {
            continue;
        }
        let dir = out.join(split);
        for sub in ["rgb", "depth", "mask"] {
            std::fs::create_dir_all(dir.join(sub)).map_err(io(&dir.join(sub)))?;
        }
        for v in views.iter_mut() {
            let (rgb, depth, mask) = render_view(v);
            let img = dir.join("rgb").join(format!("{}.png", v.name));
            crate::image_io::write_png(&img, v.width, v.height, &rgb).map_err(io(&img))?;
            let mpath = dir.join("mask").join(format!("{}.png", v.name));
            let m: Vec<[f64; 3]> = mask
                .iter()
                .map(|&b| if b { [1.0; 3] } else { [0.0; 3] })
                .collect();
            crate::image_io::write_png(&mpath, v.width, v.height, &m).map_err(io(&mpath))?;
            let dpath = dir.join("depth").join(format!("{}.pfm", v.name));
            write_pfm(&dpath, v.width, v.height, &depth).map_err(io(&dpath))?;
            v.image = Some(img);
            v.mask = Some(mpath);
            done += 1;
            progress(done, total);
        }
    }
    // Poses, intrinsics and scene.json through the common writer (images already in place).
    super::formats::nerfpp::write(&ds, out, [1.0; 3], &|_, _| {})?;
    Ok(ds)
}
