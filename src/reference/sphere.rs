//! Unit-sphere geometry: the far bound of the foreground (official `intersect_sphere`) and the
//! inverted-sphere parameterisation of the background (official `depth2pts_outside`).

use super::{add, cross, dot, norm, scale, TINY_NUMBER, V3};

/// Ray parameter of the far intersection with the unit sphere, or `None` where the official code
/// raises (the chord midpoint is on or outside the sphere: `|p_mid|² ≥ 1`).
pub fn intersect_sphere(o: V3, d: V3) -> Option<f64> {
    let d1 = -dot(d, o) / dot(d, d);
    let p = add(o, scale(d, d1));
    let p_norm_sq = dot(p, p);
    if !(p_norm_sq < 1.0) {
        return None;
    }
    Some(d1 + (1.0 - p_norm_sq).sqrt() / norm(d))
}

/// The background point at inverse radius `depth` = 1/r ∈ [0, 1] on the ray, as
/// `(x', y', z', 1/r)` with `(x', y', z')` a unit vector, plus its ray parameter `depth_real`
/// (with the official `+TINY_NUMBER` regulariser). Official arithmetic: NaN where `o × p_sphere`
/// vanishes (camera at the centre, rays through it).
pub fn depth2pts_outside(o: V3, d: V3, depth: f64) -> ([f64; 4], f64) {
    let d1 = -dot(d, o) / dot(d, d);
    let p_mid = add(o, scale(d, d1));
    let p_mid_norm = norm(p_mid);
    let ray_d_cos = 1.0 / norm(d);
    let d2 = (1.0 - p_mid_norm * p_mid_norm).sqrt() * ray_d_cos;
    let p_sphere = add(o, scale(d, d1 + d2));
    let axis = cross(o, p_sphere);
    let axis = scale(axis, 1.0 / norm(axis));
    let phi = p_mid_norm.asin();
    let theta = (p_mid_norm * depth).asin();
    let a = phi - theta;
    let (s, c) = a.sin_cos();
    let kxp = cross(axis, p_sphere);
    let kdp = dot(axis, p_sphere);
    let mut p = [0.0; 3];
    for i in 0..3 {
        p[i] = p_sphere[i] * c + kxp[i] * s + axis[i] * kdp * (1.0 - c);
    }
    let n = norm(p);
    let depth_real = 1.0 / (depth + TINY_NUMBER) * theta.cos() * ray_d_cos + d1;
    ([p[0] / n, p[1] / n, p[2] / n, depth], depth_real)
}

/// Robust far bound: the positive root of `|o + t·d| = 1` computed without cancellation
/// (`a t² + 2bt + c = 0`, `c = |o|² − 1 < 0` inside the sphere). `None` for origins on or
/// outside the sphere.
pub fn intersect_sphere_robust(o: V3, d: V3) -> Option<f64> {
    let (a, b, c) = (dot(d, d), dot(d, o), dot(o, o) - 1.0);
    if !(c < 0.0) || !(a > 0.0) {
        return None;
    }
    let sq = (b * b - a * c).max(0.0).sqrt();
    Some(if b <= 0.0 {
        (sq - b) / a
    } else {
        -c / (b + sq)
    })
}

/// Robust inverted-sphere point: rotation axis `(o × d)/|o × d|` (the direction of the official
/// `o × p_sphere` for t > 0, without its cancellation), chord distance `|o × d|/|d|`; where
/// `o × d = 0` the rotation angle is 0 and the point is `p_sphere`, the limit of the official 0/0.
pub fn depth2pts_outside_robust(o: V3, d: V3, depth: f64) -> [f64; 4] {
    let t = intersect_sphere_robust(o, d).unwrap_or(0.0);
    let ps = add(o, scale(d, t));
    let ps = scale(ps, 1.0 / norm(ps));
    let oxd = cross(o, d);
    let l = norm(oxd);
    let m = (l / norm(d)).clamp(0.0, 1.0);
    let a = m.asin() - (m * depth.clamp(0.0, 1.0)).asin();
    let mut p = ps;
    if l > 0.0 && a != 0.0 {
        let k = scale(oxd, 1.0 / l);
        let (s, c) = a.sin_cos();
        let kxp = cross(k, ps);
        let kdp = dot(k, ps);
        for i in 0..3 {
            p[i] = ps[i] * c + kxp[i] * s + k[i] * kdp * (1.0 - c);
        }
    }
    let n = norm(p);
    [p[0] / n, p[1] / n, p[2] / n, depth]
}
