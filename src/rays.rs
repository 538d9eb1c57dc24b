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

/// The most a pixel's camera-space direction `(x, y, 1)` may lean: `|x|, |y| ≤ 1000`, a field
/// of view under 179.9°. A larger value comes from a focal length that is zero, absurdly small or
/// not finite, and would give ray directions whose squared length overflows in f32.
pub const MAX_RAY_SLOPE: f64 = 1000.0;

/// The least the image's corner rays must lean: `1e-6`, a field of view of 0.0001°; below it
/// the focal length is absurdly large and every ray of the image is the same in f32.
pub const MIN_RAY_SLOPE: f64 = 1e-6;

impl Camera {
    /// Checks that every ray of the image is well defined: `fx`, `fy` positive and finite, `s`,
    /// `cx`, `cy` finite, each pixel's direction within [`MAX_RAY_SLOPE`] (the corners bound
    /// them: the direction is affine in the pixel), and the pose finite. Says what is wrong.
    pub fn check(&self) -> Result<(), String> {
        let k = &self.intrinsics;
        let (fx, s, cx, fy, cy) = (k[0][0], k[0][1], k[0][2], k[1][1], k[1][2]);
        if !(fx.is_finite() && fy.is_finite() && fx > 0.0 && fy > 0.0) {
            return Err(format!(
                "focal length fx = {fx}, fy = {fy}: must be positive and finite"
            ));
        }
        if !(s.is_finite() && cx.is_finite() && cy.is_finite()) {
            return Err(format!(
                "principal point ({cx}, {cy}) or skew {s} is not finite"
            ));
        }
        if self.c2w.iter().flatten().any(|v| !v.is_finite()) {
            return Err("the pose is not finite".into());
        }
        let mut widest = 0f64;
        for (u, v) in [
            (0.0, 0.0),
            (self.width as f64, 0.0),
            (0.0, self.height as f64),
            (self.width as f64, self.height as f64),
        ] {
            let yc = (v - cy) / fy;
            let xc = (u - cx - s * yc) / fx;
            widest = widest.max(xc.abs()).max(yc.abs());
            if !(xc.abs() <= MAX_RAY_SLOPE && yc.abs() <= MAX_RAY_SLOPE) {
                return Err(format!(
                    "focal length fx = {fx}, fy = {fy} with principal point ({cx}, {cy}) gives the corner pixel ({u}, {v}) a direction ({xc:.3e}, {yc:.3e}, 1): over the {MAX_RAY_SLOPE} a {}x{} view may lean (a field of view of 179.9°); the focal length is degenerate",
                    self.width, self.height
                ));
            }
        }
        if widest < MIN_RAY_SLOPE {
            return Err(format!(
                "focal length fx = {fx}, fy = {fy} on a {}x{} view gives a field of view under 0.0001°: every ray is the same; the focal length is degenerate",
                self.width, self.height
            ));
        }
        Ok(())
    }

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
