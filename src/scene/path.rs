//! Camera paths: an orbit or spiral around an axis fitted to the cameras (mean up vector through
//! the point all optical axes pass closest to), or smooth interpolation through key views
//! (slerped rotations, Catmull–Rom positions: C¹).

use glam::{DMat3, DQuat, DVec3};

use super::dataset::View;
use super::geometry::{centre, look_at, rigid, rotation};

/// The point nearest to every optical axis, least squares: Σ(I − ddᵀ)p = Σ(I − ddᵀ)c; the mean
/// centre where the axes are (nearly) parallel.
pub fn focus_point(views: &[View]) -> [f64; 3] {
    let (mut a, mut b) = (DMat3::ZERO, DVec3::ZERO);
    for v in views {
        let d = rotation(&v.c2w).z_axis.normalize();
        let m = DMat3::IDENTITY - DMat3::from_cols(d * d.x, d * d.y, d * d.z);
        a += m;
        b += m * DVec3::from(centre(&v.c2w));
    }
    if a.determinant().abs() < 1e-9 {
        let n = views.len() as f64;
        return (views
            .iter()
            .map(|v| DVec3::from(centre(&v.c2w)))
            .sum::<DVec3>()
            / n)
            .into();
    }
    (a.inverse() * b).into()
}

/// `n` views orbiting the fitted axis at the cameras' mean radius and height (`spiral`: the
/// height and radius oscillate), looking at the focus point, with the first view's intrinsics.
pub fn orbit(views: &[View], n: usize, spiral: bool, radius_scale: f64) -> Vec<View> {
    // Up: against the cameras' mean y (down) axis.
    let up = -views
        .iter()
        .map(|v| rotation(&v.c2w).y_axis)
        .sum::<DVec3>()
        .normalize();
    let focus = DVec3::from(focus_point(views));
    let rel: Vec<DVec3> = views
        .iter()
        .map(|v| DVec3::from(centre(&v.c2w)) - focus)
        .collect();
    let count = rel.len() as f64;
    let height = rel.iter().map(|r| r.dot(up)).sum::<f64>() / count;
    let radius = radius_scale
        * rel
            .iter()
            .map(|r| (r.length_squared() - r.dot(up).powi(2)).max(0.0).sqrt())
            .sum::<f64>()
        / count;
    // An orthonormal basis of the orbit's plane.
    let seed = if DVec3::X.dot(up).abs() > 0.9 {
        DVec3::Z
    } else {
        DVec3::X
    };
    let e1 = (seed - up * seed.dot(up)).normalize();
    let e2 = up.cross(e1);
    (0..n)
        .map(|i| {
            let a = std::f64::consts::TAU * i as f64 / n as f64;
            let (r, h) = if spiral {
                (
                    radius * (1.0 + 0.15 * (2.0 * a).sin()),
                    height + 0.5 * radius * a.sin() * 0.3,
                )
            } else {
                (radius, height)
            };
            let pos = focus + r * (a.cos() * e1 + a.sin() * e2) + h * up;
            View {
                name: format!("{i:05}"),
                image: None,
                mask: None,
                c2w: look_at(pos.into(), focus.into(), up.into()),
                ..views[0].clone()
            }
        })
        .collect()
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
    let p = |i: isize| DVec3::from(centre(&keys[i.clamp(0, segs as isize) as usize].c2w));
    let q = |i: usize| DQuat::from_mat3(&rotation(&keys[i].c2w)).normalize();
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
            let pos = 0.5
                * (2.0 * p1
                    + (p2 - p0) * t
                    + (2.0 * p0 - 5.0 * p1 + 4.0 * p2 - p3) * (t * t)
                    + (3.0 * p1 - p0 - 3.0 * p2 + p3) * (t * t * t));
            // slerp takes the shorter arc (it flips the sign of an opposite quaternion).
            let r = DMat3::from_quat(q(i).slerp(q(i + 1), t).normalize());
            View {
                name: format!("{f:05}"),
                image: None,
                mask: None,
                c2w: rigid(r, pos),
                ..keys[i].clone()
            }
        })
        .collect()
}

/// The most frames a camera-path JSON may hold (a bound on what an untrusted file allocates).
pub const MAX_PATH_FRAMES: usize = 1 << 20;

/// An image dimension of a camera file: `v[key]`, an integer in 1..=65536.
pub fn json_dim(
    v: &serde_json::Value,
    key: &str,
    path: &std::path::Path,
) -> Result<usize, super::dataset::DatasetError> {
    use super::dataset::invalid;
    let d = v[key]
        .as_u64()
        .ok_or_else(|| invalid(path, format!("`{key}` missing (a positive integer)")))?;
    if d == 0 || d > 1 << 16 {
        return Err(invalid(path, format!("`{key}` {d}: must be 1..=65536")));
    }
    Ok(d as usize)
}

/// Reads a camera-path JSON file (see [`parse_json`]).
pub fn read_json(path: &std::path::Path) -> Result<Vec<View>, super::dataset::DatasetError> {
    parse_json(&super::formats::read_text(path)?, path)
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
    parse_value(&v, path)
}

/// [`parse_json`] of an already parsed value.
pub fn parse_value(
    v: &serde_json::Value,
    path: &std::path::Path,
) -> Result<Vec<View>, super::dataset::DatasetError> {
    use super::dataset::invalid;
    let (w, h) = (json_dim(v, "width", path)?, json_dim(v, "height", path)?);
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
            Ok(View::without_image(format!("{i:05}"), w, h, k, c2w))
        })
        .collect()
}
