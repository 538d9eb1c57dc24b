//! The twin of `lattice_fg` (glsl/sample/lattice_fg.comp): a coarse level's foreground σ from
//! its density lattice, trilinear between the corners of the cell holding the point.

use crate::nerf::lattice::DensityLattice;

/// σ of lattice `l` at `p` (the cell and the fractions in f32 as the shader computes them,
/// the interpolation in f64).
pub fn sigma_at(l: &DensityLattice, p: [f32; 3]) -> f64 {
    let r = l.res as usize;
    let scale = 0.5 * l.res as f32;
    let mut i = [0usize; 3];
    let mut f = [0f64; 3];
    for a in 0..3 {
        let u = ((p[a] + 1.0) * scale).clamp(0.0, l.res as f32);
        let c = (u.floor() as usize).min(r - 1);
        i[a] = c;
        f[a] = (u - c as f32) as f64;
    }
    let mut s = 0.0;
    for k in 0..8 {
        let c = [k & 1, k >> 1 & 1, k >> 2];
        let w: f64 = (0..3)
            .map(|a| if c[a] == 1 { f[a] } else { 1.0 - f[a] })
            .product();
        let id = ((i[2] + c[2]) * (r + 1) + i[1] + c[1]) * (r + 1) + i[0] + c[0];
        s += w * l.sigma[id] as f64;
    }
    s
}
