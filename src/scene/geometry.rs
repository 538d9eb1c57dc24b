//! 4x4 row-major camera matrices (`[[f64; 4]; 4]`) and the conventions between capture formats.
//! OpenCV camera axes (x right, y down, z forward) are nerfpp's; OpenGL/Blender use
//! (x right, y up, z back); LLFF stores (down, right, back).

pub type Mat4 = [[f64; 4]; 4];

pub const IDENTITY: Mat4 = [
    [1.0, 0.0, 0.0, 0.0],
    [0.0, 1.0, 0.0, 0.0],
    [0.0, 0.0, 1.0, 0.0],
    [0.0, 0.0, 0.0, 1.0],
];

/// A camera at `pos` looking at `target` with world "up" `up`, OpenCV axes (x right, y down,
/// z forward): z = (target − pos)/|·|, x = (z × up)/|·|, y = z × x.
pub fn look_at(pos: [f64; 3], target: [f64; 3], up: [f64; 3]) -> Mat4 {
    use crate::reference::{cross, sub, unit};
    let z = unit(sub(target, pos));
    let x = unit(cross(z, up));
    let y = cross(z, x);
    let mut m = IDENTITY;
    for i in 0..3 {
        m[i][0] = x[i];
        m[i][1] = y[i];
        m[i][2] = z[i];
        m[i][3] = pos[i];
    }
    m
}

pub fn mul(a: &Mat4, b: &Mat4) -> Mat4 {
    let mut m = [[0.0; 4]; 4];
    for i in 0..4 {
        for j in 0..4 {
            m[i][j] = (0..4).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    m
}

/// Inverse of a rigid transform `[R | t]` (R orthonormal): `[Rᵀ | −Rᵀt]`.
pub fn rigid_inverse(m: &Mat4) -> Mat4 {
    let mut r = IDENTITY;
    for i in 0..3 {
        for j in 0..3 {
            r[i][j] = m[j][i];
        }
        r[i][3] = -(0..3).map(|k| m[k][i] * m[k][3]).sum::<f64>();
    }
    r
}

/// Camera centre (translation column) of a camera-to-world matrix.
pub fn centre(c2w: &Mat4) -> [f64; 3] {
    [c2w[0][3], c2w[1][3], c2w[2][3]]
}

/// OpenGL/Blender camera-to-world (x right, y up, z back) → OpenCV (negate columns 1 and 2).
pub fn opengl_to_opencv(c2w: &Mat4) -> Mat4 {
    let mut m = *c2w;
    for row in m.iter_mut().take(3) {
        row[1] = -row[1];
        row[2] = -row[2];
    }
    m
}

/// Rotation matrix of a unit quaternion `(w, x, y, z)` (COLMAP's `qvec`).
pub fn quat_to_rot(q: [f64; 4]) -> [[f64; 3]; 3] {
    let n = (q.iter().map(|v| v * v).sum::<f64>()).sqrt();
    let [w, x, y, z] = q.map(|v| v / n);
    [
        [
            1.0 - 2.0 * (y * y + z * z),
            2.0 * (x * y - w * z),
            2.0 * (x * z + w * y),
        ],
        [
            2.0 * (x * y + w * z),
            1.0 - 2.0 * (x * x + z * z),
            2.0 * (y * z - w * x),
        ],
        [
            2.0 * (x * z - w * y),
            2.0 * (y * z + w * x),
            1.0 - 2.0 * (x * x + y * y),
        ],
    ]
}

/// Intrinsics 4x4 of a pinhole camera.
pub fn pinhole(fx: f64, fy: f64, cx: f64, cy: f64) -> Mat4 {
    [
        [fx, 0.0, cx, 0.0],
        [0.0, fy, cy, 0.0],
        [0.0, 0.0, 1.0, 0.0],
        [0.0, 0.0, 0.0, 1.0],
    ]
}

/// Projects the world point `p` through a camera: pixel `(u, v)` (pixel centres at +0.5, so the
/// centre of pixel (i, j) is (i + 0.5, j + 0.5)) and depth along the optical axis.
pub fn project(k: &Mat4, c2w: &Mat4, p: [f64; 3]) -> ([f64; 2], f64) {
    let w2c = rigid_inverse(c2w);
    let c: Vec<f64> = (0..3)
        .map(|i| (0..3).map(|j| w2c[i][j] * p[j]).sum::<f64>() + w2c[i][3])
        .collect();
    let u = (k[0][0] * c[0] + k[0][1] * c[1]) / c[2] + k[0][2];
    let v = k[1][1] * c[1] / c[2] + k[1][2];
    ([u, v], c[2])
}

/// Unit quaternion `(w, x, y, z)` of the rotation block of `m` (inverse of [`quat_to_rot`]).
pub fn rot_to_quat(m: &[[f64; 4]; 4]) -> [f64; 4] {
    let t = m[0][0] + m[1][1] + m[2][2];
    let q = if t > 0.0 {
        let s = (t + 1.0).sqrt() * 2.0;
        [
            0.25 * s,
            (m[2][1] - m[1][2]) / s,
            (m[0][2] - m[2][0]) / s,
            (m[1][0] - m[0][1]) / s,
        ]
    } else if m[0][0] > m[1][1] && m[0][0] > m[2][2] {
        let s = (1.0 + m[0][0] - m[1][1] - m[2][2]).sqrt() * 2.0;
        [
            (m[2][1] - m[1][2]) / s,
            0.25 * s,
            (m[0][1] + m[1][0]) / s,
            (m[0][2] + m[2][0]) / s,
        ]
    } else if m[1][1] > m[2][2] {
        let s = (1.0 + m[1][1] - m[0][0] - m[2][2]).sqrt() * 2.0;
        [
            (m[0][2] - m[2][0]) / s,
            (m[0][1] + m[1][0]) / s,
            0.25 * s,
            (m[1][2] + m[2][1]) / s,
        ]
    } else {
        let s = (1.0 + m[2][2] - m[0][0] - m[1][1]).sqrt() * 2.0;
        [
            (m[1][0] - m[0][1]) / s,
            (m[0][2] + m[2][0]) / s,
            (m[1][2] + m[2][1]) / s,
            0.25 * s,
        ]
    };
    let l = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    q.map(|v| v / l)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The rotation is orthonormal and right-handed, the camera sits at `pos`, looks along
    /// +z at `target`, and its y axis (down in OpenCV) points against `up`, so `target`
    /// projects to the principal point.
    #[test]
    fn look_at_points_z_at_the_target_and_y_against_up() {
        for (pos, target, up) in [
            ([0.0, -0.5, 3.0], [0.0, 0.05, 0.0], [0.0, -1.0, 0.0]),
            ([2.0, 1.0, -1.0], [0.3, -0.2, 0.1], [0.0, 0.0, 1.0]),
            ([-1.0, 4.0, 0.5], [0.0, 0.0, 0.0], [1.0, 0.0, 0.0]),
        ] {
            let m = look_at(pos, target, up);
            let col = |j: usize| [m[0][j], m[1][j], m[2][j]];
            let dot = crate::reference::dot;
            for a in 0..3 {
                for b in 0..3 {
                    let want = if a == b { 1.0 } else { 0.0 };
                    assert!(
                        (dot(col(a), col(b)) - want).abs() < 1e-12,
                        "{pos:?}: axes {a} {b}"
                    );
                }
            }
            let det = dot(crate::reference::cross(col(0), col(1)), col(2));
            assert!((det - 1.0).abs() < 1e-12, "right-handed");
            assert_eq!(col(3), pos);
            let d: Vec<f64> = (0..3).map(|i| target[i] - pos[i]).collect();
            let len = d.iter().map(|x| x * x).sum::<f64>().sqrt();
            for i in 0..3 {
                assert!(
                    (col(2)[i] - d[i] / len).abs() < 1e-12,
                    "z toward the target"
                );
            }
            // y against the component of `up` orthogonal to the view direction.
            assert!(dot(col(1), up) < 0.0, "y (down) against up");
            assert!(dot(col(0), up).abs() < 1e-12, "x level");
            let k = pinhole(100.0, 100.0, 32.0, 24.0);
            let (px, depth) = project(&k, &m, target);
            assert!(
                (px[0] - 32.0).abs() < 1e-9 && (px[1] - 24.0).abs() < 1e-9,
                "{px:?}"
            );
            assert!((depth - len).abs() < 1e-9);
        }
    }
}
