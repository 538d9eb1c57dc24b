//! The twin of `march_fg` / `march_bg` (glsl/composite/march.comp): early ray termination's
//! running transmittance, the product of the evaluated samples' factors as the compositing has
//! them (official: 1 − α + TINY, robust: exp(−τ)), segment by segment near to far, the
//! foreground's carried into the background.

/// One sample's transmittance factor, as the compositing has it (σ ≥ 0 after activation).
pub fn trans_factor(sigma: f64, dist: f64, robust: bool) -> f64 {
    if robust {
        let tau = if dist > 0.0 && sigma > 0.0 {
            sigma * dist
        } else {
            0.0
        };
        (-tau).exp()
    } else {
        // 1 − (1 − e) + TINY as the kernel writes it: e + TINY (OFFICIAL_FACTOR).
        (-sigma * dist).exp() + 1e-6
    }
}

/// Multiplies `t` by the foreground samples `range`'s factors of the transmittance (early ray
/// termination), one after another.
pub fn fg_factor(
    t: &mut f64,
    range: std::ops::Range<usize>,
    fg_z: &[f64],
    fg_sigma: &[f64],
    far: f64,
    d_norm: f64,
    robust: bool,
) {
    let n_s = fg_z.len();
    for j in range {
        let next = if j + 1 < n_s { fg_z[j + 1] } else { far };
        *t *= trans_factor(fg_sigma[j], d_norm * (next - fg_z[j]), robust);
    }
}

/// Multiplies `t` by the background samples `range`'s factors of the transmittance (near to
/// far: position j is `bg_z[n − 1 − j]`; early ray termination), one after another.
pub fn bg_factor(
    t: &mut f64,
    range: std::ops::Range<usize>,
    bg_z: &[f64],
    bg_sigma: &[f64],
    robust: bool,
) {
    let nb = bg_z.len();
    for jj in range {
        let ii = nb - 1 - jj;
        let dist = if jj + 1 < nb {
            bg_z[ii] - bg_z[ii - 1]
        } else {
            1e10
        };
        *t *= if robust && jj + 1 == nb {
            if bg_sigma[ii] > 0.0 {
                0.0
            } else {
                1.0
            }
        } else {
            trans_factor(bg_sigma[ii], dist, robust)
        };
    }
}
