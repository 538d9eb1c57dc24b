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
