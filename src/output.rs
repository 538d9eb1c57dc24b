//! Per-ray render results, one [`LevelOutput`] per cascade level, shared by the GPU renderer and
//! the CPU twin. Keys follow the oracle files (`rgb`, `fg_rgb`, `bg_rgb`, `fg_depth`, `bg_depth`,
//! `bg_lambda`, and with debug output `fg_z_vals`, `bg_z_vals`, `fg_weights`, `bg_weights`).

use serde::Serialize;

/// Results of one cascade level for `n_rays` rays. Flat row-major arrays.
#[derive(Clone, Debug, Default, Serialize, PartialEq)]
pub struct LevelOutput {
    #[serde(skip)]
    pub n_rays: usize,
    /// Samples per ray at this level (foreground and background alike).
    #[serde(skip)]
    pub n_samples: usize,
    pub rgb: Vec<[f64; 3]>,
    pub fg_rgb: Vec<[f64; 3]>,
    /// Already multiplied by `bg_lambda` (Eq. 4), as the official code returns it.
    pub bg_rgb: Vec<[f64; 3]>,
    pub fg_depth: Vec<f64>,
    /// In 1/r units, multiplied by `bg_lambda`.
    pub bg_depth: Vec<f64>,
    pub bg_lambda: Vec<f64>,
    /// Σ fg weights: the foreground opacity.
    pub fg_weights_sum: Vec<f64>,
    /// The foreground far bound (official `fg_far_depth`).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub fg_z_max: Vec<f64>,
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub fg_z_vals: Vec<Vec<f64>>,
    /// Ascending 1/r, as sampled.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub bg_z_vals: Vec<Vec<f64>>,
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub fg_weights: Vec<Vec<f64>>,
    /// In the official flipped order (index 0 = the sphere, 1/r = 1).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub bg_weights: Vec<Vec<f64>>,
}

/// All levels of a render.
#[derive(Clone, Debug, Default, Serialize, PartialEq)]
pub struct RenderOutput {
    pub levels: Vec<LevelOutput>,
    /// MLP evaluations per cascade level (every level, returned or not) and volume
    /// ([foreground, background]): the samples the render did not leave out.
    #[serde(skip)]
    pub mlp_evals: Vec<[u64; 2]>,
}

impl RenderOutput {
    /// MLP evaluations per ray, all levels and volumes together.
    pub fn mlp_evals_per_ray(&self) -> f64 {
        let n = self.levels.first().map_or(0, |l| l.n_rays).max(1);
        self.mlp_evals.iter().flatten().sum::<u64>() as f64 / n as f64
    }

    /// Drops the per-sample arrays (what `render-rays` writes without `--debug`).
    pub fn strip_debug(&mut self) {
        for l in &mut self.levels {
            l.fg_z_max.clear();
            l.fg_z_vals.clear();
            l.bg_z_vals.clear();
            l.fg_weights.clear();
            l.bg_weights.clear();
        }
    }
}
