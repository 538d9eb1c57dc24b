//! The twin of `cull_fg` / `cull_bg` (glsl/sample/cull.comp): which samples a render leaves
//! out — the compacted sample lists the MLP runs over — and why.

use super::lattice_fg;

/// Samples a render leaves out (the renderer's `empty_below` and `spent_below`): σ = 0 and
/// rgb = 0 there, everything else as the exact render.
#[derive(Clone, Copy, Debug, Default)]
pub struct Cull<'a> {
    /// Samples whose f32 point lies in a clear cell of these grids (every level; fg: o + z·d,
    /// bg: (x', y', z', 1/r)).
    pub grid: Option<&'a crate::nerf::occupancy::Occupancy>,
    /// Background samples of the last level's rays whose foreground transmittance is below this.
    pub spent_below: f64,
    /// Early ray termination in the last level (0: off): its samples in segments of `segment`
    /// per ray, near to far (foreground, then background); a segment is left out when the
    /// ray's transmittance in front of it is below this. That transmittance is the product of
    /// the evaluated samples' factors as the compositing has them (official: 1 − α + TINY,
    /// robust: exp(−τ)), the foreground's carried into the background (glsl/composite/march.comp).
    pub stop_below: f64,
    /// Samples per segment (with `stop_below`).
    pub segment: usize,
    /// Density lattices of the levels before the last (empty: none): level m takes its
    /// foreground σ from `coarse_lattice[m]` (trilinear, at every sample; no MLP, rgb = 0; the
    /// grid does not apply there), so the lattice places the last level's samples
    /// ([`crate::nerf::lattice::DensityLattice`]).
    pub coarse_lattice: &'a [crate::nerf::lattice::DensityLattice],
    /// Per-ray importance counts in the last level (0: off): a volume's ray draws a subset of
    /// the level's `n` importance samples ([`super::sample::adaptive_draws`]: between w = ⌈adaptive·c⌉ and
    /// 2w of them, every s-th of the exact render's), `c` its share of the ray's colour at
    /// the level before (fg: Σ w_fg; bg: bg_lambda·Σ w_bg); the other slots repeat the ray's
    /// first sample of the level before, and samples whose interval is empty get no MLP work
    /// (α = 0 there anyway).
    pub adaptive: f64,
}

/// Whether `cull` leaves out the foreground sample at `p32` (its f32 point, as the device
/// forms it) of level `m`, in the order the kernels decide it: the ray is `spent` (early ray
/// termination), a density lattice gives the level's σ (before the `last` level), its
/// interval is empty (per-ray importance counts), or its grid cell is clear. Some(σ): left
/// out with this σ (the lattice's, else 0; rgb = 0); None: the MLP evaluates it.
pub fn fg_left_out(
    cull: &Cull,
    m: usize,
    last: bool,
    spent: bool,
    empty_interval: bool,
    p32: [f32; 3],
) -> Option<f64> {
    if spent {
        Some(0.0)
    } else if let Some(lat) = cull.coarse_lattice.get(m).filter(|_| !last) {
        Some(lattice_fg::sigma_at(lat, p32))
    } else if empty_interval || cull.grid.is_some_and(|g| !g.occupied(m, p32)) {
        Some(0.0)
    } else {
        None
    }
}

/// Whether `cull` leaves out the background sample at `p4` = (x', y', z', 1/r) of level `m`:
/// the background is `skipped` (a bounded scene, or behind a spent foreground), its grid cell
/// is clear, its interval is empty, or the ray is `spent`.
pub fn bg_left_out(
    cull: &Cull,
    m: usize,
    skipped: bool,
    spent: bool,
    empty_interval: bool,
    p4: [f64; 4],
) -> bool {
    let clear = cull
        .grid
        .is_some_and(|g| !g.bg_occupied(m, p4.map(|v| v as f32)));
    skipped || clear || empty_interval || spent
}
