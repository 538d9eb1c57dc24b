//! The renderer's input: rays and pinhole cameras (below both the GPU path and its twin).
//! Camera rays, the official `get_rays_single_image`: OpenCV pinhole, pixel centres at +0.5,
//! `ray_d = R·K⁻¹·[u+0.5, v+0.5, 1]ᵀ` (not normalised), `ray_o` = camera centre.
//! Rays are row-major over pixels (`index = v·W + u`).

/// A batch of rays, f32 as the renderer consumes them.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Rays {
    pub origin: Vec<[f32; 3]>,
    pub dir: Vec<[f32; 3]>,
    /// Per-ray near bound (`min_depth`).
    pub min_depth: Vec<f32>,
}

impl Rays {
    pub fn len(&self) -> usize {
        self.origin.len()
    }
    pub fn is_empty(&self) -> bool {
        self.origin.is_empty()
    }
    /// Rays `[start, end)`.
    pub fn slice(&self, start: usize, end: usize) -> Rays {
        Rays {
            origin: self.origin[start..end].to_vec(),
            dir: self.dir[start..end].to_vec(),
            min_depth: self.min_depth[start..end].to_vec(),
        }
    }
}

/// A pinhole camera: 3x3 intrinsics `k` and camera-to-world `c2w` (OpenCV axes), row-major 4x4.
#[derive(Clone, Debug, PartialEq)]
pub struct Camera {
    pub width: usize,
    pub height: usize,
    pub intrinsics: [[f64; 4]; 4],
    pub c2w: [[f64; 4]; 4],
}

impl Camera {
    /// All rays of the image, computed in f64 and rounded to f32.
    pub fn rays(&self, min_depth: f32) -> Rays {
        let mut rays = Rays::default();
        for v in 0..self.height {
            for u in 0..self.width {
                let (o, d) = self.ray(u, v);
                rays.origin.push(o);
                rays.dir.push(d);
                rays.min_depth.push(min_depth);
            }
        }
        rays
    }

    /// The ray (origin, direction) through the centre of pixel `(u, v)`, computed in f64 and
    /// rounded to f32 (the rays of [`Camera::rays`], one at a time).
    pub fn ray(&self, u: usize, v: usize) -> ([f32; 3], [f32; 3]) {
        let k = &self.intrinsics;
        // K⁻¹ for an upper-triangular pinhole K = [[fx, s, cx], [0, fy, cy], [0, 0, 1]].
        let (fx, s, cx, fy, cy) = (k[0][0], k[0][1], k[0][2], k[1][1], k[1][2]);
        let o = [
            self.c2w[0][3] as f32,
            self.c2w[1][3] as f32,
            self.c2w[2][3] as f32,
        ];
        let (px, py) = (u as f64 + 0.5, v as f64 + 0.5);
        let yc = (py - cy) / fy;
        let xc = (px - cx - s * yc) / fx;
        let cam = [xc, yc, 1.0];
        let mut d = [0f32; 3];
        for (r, di) in d.iter_mut().enumerate() {
            *di = (self.c2w[r][0] * cam[0] + self.c2w[r][1] * cam[1] + self.c2w[r][2] * cam[2])
                as f32;
        }
        (o, d)
    }
}

/// `|p_mid|²` of [`crate::reference::sphere::intersect_sphere`] in float32, op for op as the official code (and the
/// shaders) compute it: the ray's line crosses the unit sphere where it is `< 1`.
pub fn chord_midpoint_sq_f32(o: [f32; 3], d: [f32; 3]) -> f32 {
    let dd = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
    let d1 = -(d[0] * o[0] + d[1] * o[1] + d[2] * o[2]) / dd;
    let p = [o[0] + d1 * d[0], o[1] + d1 * d[1], o[2] + d1 * d[2]];
    p[0] * p[0] + p[1] * p[1] + p[2] * p[2]
}
