//! The coarse level's *density lattice*: a level's foreground σ at the corners of a `res³`
//! lattice over [-1, 1]³, read by trilinear interpolation instead of the level's MLP
//! (`RenderOptions::coarse_lattice`, glsl/sample/lattice_fg.comp). Its corners are the
//! occupancy grid's lattice points ([`crate::nerf::occupancy`]), so it costs no MLP work
//! beyond the grid's.

use crate::nerf::error::RenderError;
use crate::nerf::occupancy::{cube_lattice, to_f32, touches_ball};

/// A level's foreground σ on the corners of a `res³` lattice over [-1, 1]³, read by trilinear
/// interpolation: the *density lattice* that stands in for the MLP of the levels before the
/// last (`RenderOptions::coarse_lattice`, glsl/sample/lattice_fg.comp).
///
/// Definition, for an f32 point p (as the device computes it: o + z·d, multiply then add):
/// u = (p + 1)·(res/2) per axis in f32, clamped to [0, res]; i = min(⌊u⌋, res − 1) and
/// f = u − i; σ = Σ over the 8 corners c ∈ {0, 1}³ of Π (c ? f : 1 − f) · σ[i + c]. Corner
/// (ix, iy, iz) is entry (iz·(res + 1) + iy)·(res + 1) + ix. The corners are the occupancy
/// lattice's (σ of the level's own net there), so a lattice at the grid's resolution costs no
/// MLP work beyond the grid's; corners of cells that do not touch the unit ball are never read
/// by a sample inside it and hold 0.
#[derive(Clone, Debug, PartialEq)]
pub struct DensityLattice {
    /// Cells per axis.
    pub res: u32,
    /// σ at the `(res + 1)³` corners.
    pub sigma: Vec<f32>,
}

impl DensityLattice {
    /// The lattice of `points.res` from σ at `points.points` (in that order).
    pub fn from_sigma(points: &FgLattice, sigma: &[f32]) -> Result<Self, RenderError> {
        if sigma.len() != points.points.len() {
            return Err(RenderError::Mismatch {
                what: "σ values for the density lattice's points",
                got: sigma.len(),
                want: points.points.len(),
            });
        }
        let sigma = points
            .corner
            .iter()
            .map(|&id| {
                if id == u32::MAX {
                    0.0
                } else {
                    sigma[id as usize]
                }
            })
            .collect();
        Ok(Self {
            res: points.res,
            sigma,
        })
    }
}

/// The foreground lattice of `res`: its points (corners and centres of the cells touching the
/// unit ball, xyz and a 0), which [`crate::nerf::occupancy::Occupancy::build`] asks σ at in this order, and where each
/// corner of the `(res + 1)³` lattice is among them.
pub struct FgLattice {
    pub res: u32,
    pub points: Vec<[f32; 4]>,
    /// Per corner (ix, iy, iz), at (iz·(res + 1) + iy)·(res + 1) + ix: its index in `points`,
    /// or `u32::MAX` where no cell touching the ball has it.
    corner: Vec<u32>,
}

impl FgLattice {
    pub fn new(res: u32) -> Self {
        let (points, _, corner) = cube_lattice(res, |c| touches_ball(c, res));
        Self {
            res,
            points: to_f32(&points),
            corner,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_density_lattice_interpolates_trilinearly_between_its_corners() {
        // σ = an affine function of the point at every lattice point: trilinear interpolation
        // reproduces it anywhere inside the ball, and each corner lands in its own entry.
        let f = |p: [f32; 4]| 1.0 + 0.5 * p[0] as f64 - 0.25 * p[1] as f64 + 2.0 * p[2] as f64;
        let res = 8;
        let pts = FgLattice::new(res);
        let s: Vec<f32> = pts.points.iter().map(|&p| f(p) as f32).collect();
        let lat = DensityLattice::from_sigma(&pts, &s).expect("a lattice");
        assert_eq!(lat.sigma.len(), 9 * 9 * 9);
        // Corner (ix, iy, iz) = (5, 2, 7) is (0.25, -0.5, 0.75); corner (0, 0, 0), outside
        // every cell touching the ball, holds 0.
        assert_eq!(
            lat.sigma[(7 * 9 + 2) * 9 + 5] as f64,
            f([0.25, -0.5, 0.75, 0.0]) as f32 as f64
        );
        assert_eq!(lat.sigma[0], 0.0);
        for p in [[0.1f32, -0.33, 0.6], [0.0, 0.0, 0.0], [-0.7, 0.2, -0.05]] {
            let v = crate::reference::lattice_fg::sigma_at(&lat, p);
            let want = f([p[0], p[1], p[2], 0.0]);
            assert!((v - want).abs() < 1e-5, "{p:?}: {v} vs {want}");
        }
        // Points beyond the cube clamp to its border.
        assert_eq!(
            crate::reference::lattice_fg::sigma_at(&lat, [5.0, 0.0, 0.0]),
            crate::reference::lattice_fg::sigma_at(&lat, [1.0, 0.0, 0.0])
        );
        assert!(DensityLattice::from_sigma(&pts, &s[1..]).is_err());
    }
}
