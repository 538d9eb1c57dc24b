//! Architecture of a NeRF++ model: the official `MLPNet` hyper-parameters shared by the
//! foreground and background networks of every cascade level.

use serde::{Deserialize, Serialize};

/// Which arithmetic the renderer follows (see docs/USAGE.md, "Numeric modes").
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum NumericMode {
    /// The official PyTorch code's arithmetic, quirks included (TINY_NUMBER inside the
    /// transmittance cumprod, HUGE_NUMBER last background interval, mirrored background pdf).
    #[default]
    Official,
    /// Principled where the official arithmetic breaks: log-space transmittance without the
    /// additive fudge (weights sum to ≤ 1), α = 1 − exp(−σδ) without cancellation, no Inf·0, empty
    /// intervals where far < near, the last background interval as its limit, a stable
    /// inverted-sphere mapping (camera at the centre included), and the background importance
    /// samples drawn from the correctly ordered pdf.
    Robust,
}

impl NumericMode {
    /// The specialisation constant every numeric-mode-dependent kernel declares
    /// (`constant_id = 10 const bool ROBUST`), with this mode's value.
    pub fn spec(self) -> (&'static str, u32) {
        ("ROBUST", u32::from(self == NumericMode::Robust))
    }

    pub fn name(self) -> &'static str {
        match self {
            NumericMode::Official => "official",
            NumericMode::Robust => "robust",
        }
    }
}

/// What lies behind the foreground's unit sphere.
#[derive(Clone, Copy, Debug, PartialEq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Background {
    /// The paper's inverted-sphere background NeRF (`bg_net` of every level).
    #[default]
    Nerf,
    /// A bounded scene: no background network; this constant linear RGB lies behind the
    /// foreground, `rgb = fg_rgb + bg_lambda · colour` (how captures with alpha are composited
    /// on import).
    Colour([f32; 3]),
}

impl Background {
    pub fn is_nerf(&self) -> bool {
        *self == Background::Nerf
    }

    /// The constant colour of a bounded scene.
    pub fn colour(&self) -> Option<[f32; 3]> {
        match *self {
            Background::Nerf => None,
            Background::Colour(c) => Some(c),
        }
    }
}

/// The official NeRF++ network configuration (`ddp_train_nerf.py` arguments).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ModelConfig {
    /// Number of base layers `D` (official `netdepth`).
    pub netdepth: usize,
    /// Hidden width `W` (official `netwidth`).
    pub netwidth: usize,
    /// Positional-encoding frequencies `L` for positions (official `max_freq_log2`).
    pub max_freq_log2: usize,
    /// Positional-encoding frequencies for view directions (`max_freq_log2_viewdirs`).
    pub max_freq_log2_viewdirs: usize,
    /// Samples per cascade level: level 0 uniform, level 1 importance samples added to level 0.
    pub cascade_samples: Vec<usize>,
    /// Base-layer indices after which the encoded position is concatenated (official `[4]`).
    pub skips: Vec<usize>,
    /// The background network, or a constant colour (a bounded scene: the model has no
    /// `bg_net` tensors and no stage evaluates the background).
    #[serde(default, skip_serializing_if = "Background::is_nerf")]
    pub background: Background,
}

/// Width of the remap layer: hard-coded to 256 in the official `MLPNet`, whatever `W` is.
pub const REMAP_WIDTH: usize = 256;

impl ModelConfig {
    /// Checks what every model must satisfy before anything is allocated for it: an even width,
    /// at least one layer, at least 3 samples on every level, and every size within what the
    /// fused kernels hold ([`crate::abi::render`]: width ≤ 256, depth ≤ 12, encodings ≤ 84 / 27
    /// wide, ≤ 512 samples per ray), so that a model file of a few bytes cannot ask for an
    /// unbounded network.
    pub fn validate(&self) -> Result<(), String> {
        use crate::abi::render::{
            MAX_DIR_EMBED, MAX_LAYERS, MAX_POS_EMBED, MAX_SAMPLES, MAX_WIDTH,
        };
        if self.netdepth == 0 || self.netwidth < 2 || self.netwidth % 2 != 0 {
            return Err(format!(
                "netdepth {} / netwidth {} must be ≥ 1 / even",
                self.netdepth, self.netwidth
            ));
        }
        let max_depth = MAX_LAYERS - 4; // + σ head, remap, view branch, rgb head
        if self.netdepth > max_depth || self.netwidth > MAX_WIDTH {
            return Err(format!(
                "netdepth {} / netwidth {}: the kernels hold at most {max_depth} layers of width {MAX_WIDTH}",
                self.netdepth, self.netwidth
            ));
        }
        // Encoded widths, computed without overflow for any input.
        let pos = self
            .max_freq_log2
            .saturating_mul(2)
            .saturating_add(1)
            .saturating_mul(4);
        let dir = self
            .max_freq_log2_viewdirs
            .saturating_mul(2)
            .saturating_add(1)
            .saturating_mul(3);
        if pos > MAX_POS_EMBED || dir > MAX_DIR_EMBED {
            return Err(format!(
                "max_freq_log2 {} / max_freq_log2_viewdirs {}: the kernels hold at most {} / {} frequencies",
                self.max_freq_log2,
                self.max_freq_log2_viewdirs,
                (MAX_POS_EMBED / 4 - 1) / 2,
                (MAX_DIR_EMBED / 3 - 1) / 2
            ));
        }
        if self.cascade_samples.is_empty() || self.cascade_samples.iter().any(|&n| n < 3) {
            return Err(format!(
                "cascade_samples {:?}: every level needs at least 3 samples",
                self.cascade_samples
            ));
        }
        let total = self
            .cascade_samples
            .iter()
            .try_fold(0usize, |a, &n| a.checked_add(n))
            .unwrap_or(usize::MAX);
        if total > MAX_SAMPLES {
            return Err(format!(
                "cascade_samples {:?}: {total} samples per ray, the kernels hold at most {MAX_SAMPLES}",
                self.cascade_samples
            ));
        }
        if self.skips.len() > self.netdepth {
            return Err(format!(
                "skips {:?}: more skip connections than the {} layers",
                self.skips, self.netdepth
            ));
        }
        Ok(())
    }

    /// The official paper configuration (8x256, γ10/γ4, 64+128 samples).
    pub fn paper() -> Self {
        Self {
            netdepth: 8,
            netwidth: 256,
            max_freq_log2: 10,
            max_freq_log2_viewdirs: 4,
            cascade_samples: vec![64, 128],
            skips: vec![4],
            background: Background::Nerf,
        }
    }

    /// The CPU/CI configuration of the oracle (4x64, γ6/γ2, 16+32 samples).
    pub fn tiny() -> Self {
        Self {
            netdepth: 4,
            netwidth: 64,
            max_freq_log2: 6,
            max_freq_log2_viewdirs: 2,
            cascade_samples: vec![16, 32],
            skips: vec![4],
            background: Background::Nerf,
        }
    }

    /// Between the two (6x128, γ8/γ4, 32+64 samples): the `small` training preset.
    pub fn small() -> Self {
        Self {
            netdepth: 6,
            netwidth: 128,
            max_freq_log2: 8,
            max_freq_log2_viewdirs: 4,
            cascade_samples: vec![32, 64],
            skips: vec![4],
            background: Background::Nerf,
        }
    }

    /// The volumes with a network: foreground and background, or (a bounded scene) the
    /// foreground alone.
    pub fn volumes(&self) -> &'static [Volume] {
        match self.background {
            Background::Nerf => &Volume::ALL,
            Background::Colour(_) => &[Volume::Fg],
        }
    }

    /// Encoded position width: `dim·(1 + 2L)`, `dim` = 3 (foreground) or 4 (background).
    pub fn pos_embed_dim(&self, volume: Volume) -> usize {
        volume.input_dim() * (1 + 2 * self.max_freq_log2)
    }

    /// Encoded view-direction width: `3·(1 + 2L_dir)`.
    pub fn dir_embed_dim(&self) -> usize {
        3 * (1 + 2 * self.max_freq_log2_viewdirs)
    }

    /// Whether the skip concatenation happens before base layer `i + 1` (official `MLPNet`:
    /// the loop only reaches `i ≤ D - 2`, so a skip at `D - 1` or later never triggers).
    pub fn skip_before(&self, layer: usize) -> bool {
        layer >= 1 && self.skips.contains(&(layer - 1)) && layer - 1 < self.netdepth - 1
    }

    /// Input width of base layer `i`.
    pub fn base_in_dim(&self, volume: Volume, layer: usize) -> usize {
        let pos = self.pos_embed_dim(volume);
        match layer {
            0 => pos,
            l if self.skip_before(l) => pos + self.netwidth,
            _ => self.netwidth,
        }
    }

    /// Number of samples evaluated at `level` (level 1 evaluates level-0 plus importance samples).
    pub fn samples_at(&self, level: usize) -> usize {
        self.cascade_samples[..=level].iter().sum()
    }

    /// Multiply-accumulates of the base layers and the σ head: all a level read only for its
    /// weights evaluates.
    pub fn macs_sigma(&self, volume: Volume) -> usize {
        let w = self.netwidth;
        (0..self.netdepth)
            .map(|l| self.base_in_dim(volume, l) * w)
            .sum::<usize>()
            + w
    }

    /// Multiply-accumulates of the colour branch: remap, view branch, rgb head.
    pub fn macs_colour(&self) -> usize {
        let w = self.netwidth;
        w * REMAP_WIDTH + (REMAP_WIDTH + self.dir_embed_dim()) * (w / 2) + (w / 2) * 3
    }

    /// Multiply-adds one ray costs a training step: every level's nets, colour included,
    /// forward, and as many again each for the backward MLP and the weight gradients.
    pub fn train_macs_per_ray(&self) -> usize {
        let per_sample: usize = self
            .volumes()
            .iter()
            .map(|&v| self.macs_sigma(v) + self.macs_colour())
            .sum();
        (0..self.cascade_samples.len())
            .map(|m| 3 * per_sample * self.samples_at(m))
            .sum()
    }
}

/// The two volumes of NeRF++: inside the unit sphere and the inverted sphere outside it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Volume {
    Fg,
    Bg,
}

impl Volume {
    pub const ALL: [Volume; 2] = [Volume::Fg, Volume::Bg];
    /// Raw position dimension: (x, y, z) inside, (x', y', z', 1/r) outside.
    pub fn input_dim(self) -> usize {
        match self {
            Volume::Fg => 3,
            Volume::Bg => 4,
        }
    }
    /// The official sub-module name (`fg_net` / `bg_net`).
    pub fn net_name(self) -> &'static str {
        match self {
            Volume::Fg => "fg_net",
            Volume::Bg => "bg_net",
        }
    }
}
