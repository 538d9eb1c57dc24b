//! 4x4 row-major camera matrices (`[[f64; 4]; 4]`) and the conventions between capture formats.
//! OpenCV camera axes (x right, y down, z forward) are nerfpp's; OpenGL/Blender use
//! (x right, y up, z back); LLFF stores (down, right, back). The arithmetic is glam's f64 types
//! (`DVec3`, `DMat3`, `DMat4`, `DQuat`); the row-major arrays are the interchange format.

use glam::{DMat3, DMat4, DQuat, DVec3};

pub type Mat4 = [[f64; 4]; 4];

pub const IDENTITY: Mat4 = [
    [1.0, 0.0, 0.0, 0.0],
    [0.0, 1.0, 0.0, 0.0],
    [0.0, 0.0, 1.0, 0.0],
    [0.0, 0.0, 0.0, 1.0],
];

/// The matrix as glam's column-major `DMat4`.
pub fn to_dmat4(m: &Mat4) -> DMat4 {
    DMat4::from_cols_array_2d(m).transpose()
}

/// A `DMat4` as nerfpp's row-major array.
pub fn from_dmat4(m: DMat4) -> Mat4 {
    m.transpose().to_cols_array_2d()
}

/// The rotation block.
pub fn rotation(m: &Mat4) -> DMat3 {
    DMat3::from_mat4(to_dmat4(m))
}

/// `[r | t]` with the last row `0 0 0 1`.
pub fn rigid(r: DMat3, t: DVec3) -> Mat4 {
    from_dmat4(DMat4::from_cols(
        r.x_axis.extend(0.0),
        r.y_axis.extend(0.0),
        r.z_axis.extend(0.0),
        t.extend(1.0),
    ))
}

/// A camera at `pos` looking at `target` with world "up" `up`, OpenCV axes (x right, y down,
/// z forward): z = (target − pos)/|·|, x = (z × up)/|·|, y = z × x.
pub fn look_at(pos: [f64; 3], target: [f64; 3], up: [f64; 3]) -> Mat4 {
    let (pos, target, up) = (DVec3::from(pos), DVec3::from(target), DVec3::from(up));
    let z = (target - pos).normalize();
    let x = z.cross(up).normalize();
    let y = z.cross(x);
    rigid(DMat3::from_cols(x, y, z), pos)
}

pub fn mul(a: &Mat4, b: &Mat4) -> Mat4 {
    from_dmat4(to_dmat4(a) * to_dmat4(b))
}

/// Inverse of a rigid transform `[R | t]` (R orthonormal): `[Rᵀ | −Rᵀt]`.
pub fn rigid_inverse(m: &Mat4) -> Mat4 {
    let rt = rotation(m).transpose();
    rigid(rt, -(rt * DVec3::from(centre(m))))
}

/// Camera centre (translation column) of a camera-to-world matrix.
pub fn centre(c2w: &Mat4) -> [f64; 3] {
    [c2w[0][3], c2w[1][3], c2w[2][3]]
}

/// OpenGL/Blender camera-to-world (x right, y up, z back) → OpenCV (negate columns 1 and 2);
/// its own inverse.
pub fn opengl_to_opencv(c2w: &Mat4) -> Mat4 {
    let mut m = *c2w;
    for row in m.iter_mut().take(3) {
        row[1] = -row[1];
        row[2] = -row[2];
    }
    m
}

/// Rotation matrix (row-major) of a quaternion `(w, x, y, z)` (COLMAP's `qvec`), normalised.
pub fn quat_to_rot(q: [f64; 4]) -> [[f64; 3]; 3] {
    let [w, x, y, z] = q;
    let r = DMat3::from_quat(DQuat::from_xyzw(x, y, z, w).normalize());
    r.transpose().to_cols_array_2d()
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
    let c = to_dmat4(&rigid_inverse(c2w)).transform_point3(DVec3::from(p));
    let u = (k[0][0] * c.x + k[0][1] * c.y) / c.z + k[0][2];
    let v = k[1][1] * c.y / c.z + k[1][2];
    ([u, v], c.z)
}

/// Unit quaternion `(w, x, y, z)` of the rotation block of `m` (inverse of [`quat_to_rot`]),
/// with w ≥ 0.
pub fn rot_to_quat(m: &[[f64; 4]; 4]) -> [f64; 4] {
    let q = DQuat::from_mat3(&rotation(m)).normalize();
    let q = if q.w < 0.0 { -q } else { q };
    [q.w, q.x, q.y, q.z]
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
