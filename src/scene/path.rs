//! Camera paths: an orbit or spiral around an axis fitted to the cameras (mean up vector through
//! the point all optical axes pass closest to), or smooth interpolation through key views
//! (slerped rotations, Catmull–Rom positions: C¹).

use super::dataset::View;
use super::geometry::{centre, look_at, IDENTITY};

use crate::reference::{dot, sub, unit, V3};

/// The point nearest to every optical axis, least squares: Σ(I − ddᵀ)p = Σ(I − ddᵀ)c.
pub fn focus_point(views: &[View]) -> V3 {
    let mut a = [[0.0; 3]; 3];
    let mut b = [0.0; 3];
    for v in views {
        let d = unit([v.c2w[0][2], v.c2w[1][2], v.c2w[2][2]]);
        let c = centre(&v.c2w);
        for i in 0..3 {
            for j in 0..3 {
                let m = if i == j { 1.0 } else { 0.0 } - d[i] * d[j];
                a[i][j] += m;
                b[i] += m * c[j];
            }
        }
    }
    // Cramer's rule; fall back to the mean centre when the axes are (nearly) parallel.
    let det3 = |m: &[[f64; 3]; 3]| {
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
            - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    };
    let det = det3(&a);
    if det.abs() < 1e-9 {
        let n = views.len() as f64;
        return [0, 1, 2].map(|i| views.iter().map(|v| centre(&v.c2w)[i]).sum::<f64>() / n);
    }
    [0, 1, 2].map(|k| {
        let mut m = a;
        for i in 0..3 {
            m[i][k] = b[i];
        }
        det3(&m) / det
    })
}

/// `n` views orbiting the fitted axis at the cameras' mean radius and height (`spiral`: the
/// height and radius oscillate), looking at the focus point, with the first view's intrinsics.
pub fn orbit(views: &[View], n: usize, spiral: bool, radius_scale: f64) -> Vec<View> {
    let up = unit([0, 1, 2].map(|i| -views.iter().map(|v| v.c2w[i][1]).sum::<f64>()));
    let focus = focus_point(views);
    let rel: Vec<V3> = views.iter().map(|v| sub(centre(&v.c2w), focus)).collect();
    let height = rel.iter().map(|r| dot(*r, up)).sum::<f64>() / rel.len() as f64;
    let radius = radius_scale
        * rel
            .iter()
            .map(|r| {
                let h = dot(*r, up);
                (dot(*r, *r) - h * h).max(0.0).sqrt()
            })
            .sum::<f64>()
        / rel.len() as f64;
    let seed = [1.0, 0.0, 0.0];
    let e1 = unit(if dot(seed, up).abs() > 0.9 {
        sub(
            [0.0, 0.0, 1.0],
            [up[0] * up[2], up[1] * up[2], up[2] * up[2]],
        )
    } else {
        sub(seed, [up[0] * up[0], up[1] * up[0], up[2] * up[0]])
    });
    let e2 = [
        up[1] * e1[2] - up[2] * e1[1],
        up[2] * e1[0] - up[0] * e1[2],
        up[0] * e1[1] - up[1] * e1[0],
    ];
    (0..n)
        .map(|i| {
            let t = i as f64 / n as f64;
            let a = std::f64::consts::TAU * t;
            let (r, h) = if spiral {
                (
                    radius * (1.0 + 0.15 * (2.0 * a).sin()),
                    height + 0.5 * radius * (a).sin() * 0.3,
                )
            } else {
                (radius, height)
            };
            let pos =
                [0, 1, 2].map(|k| focus[k] + r * (a.cos() * e1[k] + a.sin() * e2[k]) + h * up[k]);
            let mut c2w = look_at(pos, focus, up);
            c2w[3] = IDENTITY[3];
            View {
                name: format!("{i:05}"),
                image: None,
                mask: None,
                c2w,
                ..views[0].clone()
            }
        })
        .collect()
}

fn slerp(a: [f64; 4], mut b: [f64; 4], t: f64) -> [f64; 4] {
    let mut d: f64 = (0..4).map(|i| a[i] * b[i]).sum();
    if d < 0.0 {
        b = b.map(|v| -v);
        d = -d;
    }
    if d > 0.9995 {
        let q: Vec<f64> = (0..4).map(|i| a[i] + t * (b[i] - a[i])).collect();
        let l = q.iter().map(|v| v * v).sum::<f64>().sqrt();
        return [q[0] / l, q[1] / l, q[2] / l, q[3] / l];
    }
    let th = d.acos();
    let (sa, sb) = (((1.0 - t) * th).sin() / th.sin(), (t * th).sin() / th.sin());
    [0, 1, 2, 3].map(|i| sa * a[i] + sb * b[i])
}

/// `n` views through the key views in order: rotations slerped, positions on a Catmull–Rom
/// spline (C¹, passing through every key).
pub fn interpolate(keys: &[&View], n: usize) -> Vec<View> {
    if keys.len() == 1 || n <= 1 {
        return (0..n)
            .map(|i| View {
                name: format!("{i:05}"),
                image: None,
                mask: None,
                ..keys[0].clone()
            })
            .collect();
    }
    let segs = keys.len() - 1;
    let p = |i: isize| centre(&keys[i.clamp(0, segs as isize) as usize].c2w);
    (0..n)
        .map(|f| {
            let s = f as f64 / (n - 1) as f64 * segs as f64;
            let i = (s.floor() as usize).min(segs - 1);
            let t = s - i as f64;
            let (p0, p1, p2, p3) = (
                p(i as isize - 1),
                p(i as isize),
                p(i as isize + 1),
                p(i as isize + 2),
            );
            let pos = [0, 1, 2].map(|k| {
                0.5 * (2.0 * p1[k]
                    + (-p0[k] + p2[k]) * t
                    + (2.0 * p0[k] - 5.0 * p1[k] + 4.0 * p2[k] - p3[k]) * t * t
                    + (-p0[k] + 3.0 * p1[k] - 3.0 * p2[k] + p3[k]) * t * t * t)
            });
            let q = slerp(
                super::geometry::rot_to_quat(&keys[i].c2w),
                super::geometry::rot_to_quat(&keys[i + 1].c2w),
                t,
            );
            let r = super::geometry::quat_to_rot(q);
            let mut c2w = IDENTITY;
            for row in 0..3 {
                c2w[row][..3].copy_from_slice(&r[row]);
                c2w[row][3] = pos[row];
            }
            View {
                name: format!("{f:05}"),
                image: None,
                mask: None,
                c2w,
                ..keys[i].clone()
            }
        })
        .collect()
}

/// The most frames a camera-path JSON may hold (a bound on what an untrusted file allocates).
pub const MAX_PATH_FRAMES: usize = 1 << 20;

/// Reads a camera-path JSON file (see [`parse_json`]).
pub fn read_json(path: &std::path::Path) -> Result<Vec<View>, super::dataset::DatasetError> {
    let text = std::fs::read_to_string(path).map_err(|cause| {
        super::dataset::DatasetError::Io {
            path: path.into(),
            cause,
        }
    })?;
    parse_json(&text, path)
}

/// Parses a camera-path JSON: `{"width": W, "height": H, "frames": [{"c2w": [16 numbers,
/// row-major, OpenCV axes], "intrinsics": [16 numbers]?}, ...]}` (intrinsics default to a
/// pinhole of focal W, centred). `path` names the file in errors.
pub fn parse_json(
    text: &str,
    path: &std::path::Path,
) -> Result<Vec<View>, super::dataset::DatasetError> {
    use super::dataset::invalid;
    let v: serde_json::Value =
        serde_json::from_str(text).map_err(|e| invalid(path, format!("not JSON: {e}")))?;
    let dim = |key: &str| -> Result<usize, super::dataset::DatasetError> {
        let d = v[key]
            .as_u64()
            .ok_or_else(|| invalid(path, format!("`{key}` missing (a positive integer)")))?;
        if d == 0 || d > 1 << 16 {
            return Err(invalid(path, format!("`{key}` {d}: must be 1..=65536")));
        }
        Ok(d as usize)
    };
    let (w, h) = (dim("width")?, dim("height")?);
    let frames = v["frames"]
        .as_array()
        .ok_or_else(|| invalid(path, "`frames` missing (a list)"))?;
    if frames.len() > MAX_PATH_FRAMES {
        return Err(invalid(
            path,
            format!("{} frames: at most {MAX_PATH_FRAMES}", frames.len()),
        ));
    }
    let mat = |f: &serde_json::Value, key: &str, i: usize| {
        let a: Vec<f64> = f[key]
            .as_array()
            .ok_or_else(|| invalid(path, format!("frames[{i}].{key} missing")))?
            .iter()
            .map(|x| x.as_f64().filter(|v| v.is_finite()))
            .collect::<Option<_>>()
            .ok_or_else(|| invalid(path, format!("frames[{i}].{key}: not finite numbers")))?;
        if a.len() != 16 {
            return Err(invalid(
                path,
                format!("frames[{i}].{key}: 16 numbers expected, found {}", a.len()),
            ));
        }
        Ok([0, 1, 2, 3].map(|r| [a[4 * r], a[4 * r + 1], a[4 * r + 2], a[4 * r + 3]]))
    };
    frames
        .iter()
        .enumerate()
        .map(|(i, f)| {
            let c2w = mat(f, "c2w", i)?;
            super::matrix_txt::check_pose(&c2w, path)?;
            let k = if f.get("intrinsics").is_some() {
                let k = mat(f, "intrinsics", i)?;
                super::matrix_txt::check_intrinsics(&k, path)?;
                k
            } else {
                super::geometry::pinhole(w as f64, w as f64, w as f64 / 2.0, h as f64 / 2.0)
            };
            Ok(View {
                name: format!("{i:05}"),
                image: None,
                mask: None,
                width: w,
                height: h,
                intrinsics: k,
                c2w,
                near: None,
                far: None,
                distortion: None,
            })
        })
        .collect()
}
