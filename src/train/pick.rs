//! The preset a time budget suits on this device (`train --minutes M` without `--preset`):
//! measure the device's training arithmetic once, predict the rays each preset's step would
//! see in the budget, and take the largest preset that would see enough of them.
//!
//! The rule, [`pick_for`]: the largest preset whose budget buys it at least [`PICK_RAYS`]
//! rays, else the smallest. Per ray seen, `small` learned more than `tiny` on the two
//! captures measured, but in the same minutes it sees five times fewer rays (its
//! multiply-adds per ray are 7.0x tiny's; on a 2-core lavapipe it made 890 steps to tiny's
//! 4,538 in fifteen minutes), and `tiny` was still gaining about 0.5 dB per doubling of its
//! rays at 400,000: so on this machine class `tiny` won at fifteen minutes on both captures
//! and at sixty on both (fern +2.10 dB, mary_rose +0.76 dB; docs/PERFORMANCE.md, "Which
//! preset for a budget").
//! [`PICK_RAYS`] is the rays of the official code's run of `tiny` on the built-in scene, the
//! longest run of `tiny` there is a figure for. Where `small` overtakes `tiny` was not
//! measured (it needs a GPU): the threshold is where `tiny` has had the official run's
//! rays, not a measured crossing. Predicting a preset's rate by its multiply-adds is
//! conservative: `small`'s kernels did 1.4x more multiply-adds per second than `tiny`'s.

use std::time::Instant;

use super::{init_model, TrainConfig, DEFAULT_PRESET, PRESETS};
use crate::gpu::Context;
use crate::nerf::train_step::Trainer;
use crate::nerf::{MlpChoice, RenderError};

/// Rays a preset's budget must buy before it is picked over a smaller one: the official
/// code's 92-minute run of `tiny` on the built-in scene (9,772 steps of 1,024 rays, 26.32 dB).
pub const PICK_RAYS: f64 = 9_772.0 * 1_024.0;

/// What the probe measured and what the budget buys each preset.
#[derive(Clone, Debug, PartialEq)]
pub struct PresetPick {
    /// The preset picked.
    pub preset: &'static str,
    /// Multiply-adds per second of the probe's training step (forward, backward MLP and weight
    /// gradients of `tiny`).
    pub macs_per_s: f64,
    /// Each preset (largest first, as [`PRESETS`]) with the rays its step would see in the
    /// budget at that rate.
    pub rays: Vec<(&'static str, f64)>,
    /// Wall-clock seconds the probe took (off the run's clock); `None` for the rule alone
    /// ([`pick_for`]), which measures nothing.
    pub probe_seconds: Option<f64>,
}

impl PresetPick {
    /// One line for the user: the measurement, what each preset would see, the pick and why.
    pub fn describe(&self) -> String {
        let rays: Vec<String> = self
            .rays
            .iter()
            .map(|(n, r)| format!("{n} {}", human(*r)))
            .collect();
        let probe = self
            .probe_seconds
            .map(|s| format!(" (probe {s:.1} s)"))
            .unwrap_or_default();
        format!(
            "preset `{}` for this budget: the device trains {:.1} G multiply-adds/s{probe}, so the budget buys {} rays; a larger preset is picked once it buys {}",
            self.preset,
            self.macs_per_s / 1e9,
            rays.join(", "),
            human(PICK_RAYS)
        )
    }
}

fn human(rays: f64) -> String {
    if rays >= 1e6 {
        format!("{:.1}M", rays / 1e6)
    } else if rays >= 1e3 {
        format!("{:.0}k", rays / 1e3)
    } else {
        format!("{rays:.0}")
    }
}

/// The rule alone: at `macs_per_s` of training arithmetic for `seconds`, the largest preset
/// whose step would see at least [`PICK_RAYS`] rays, else the smallest.
pub fn pick_for(macs_per_s: f64, seconds: f64) -> PresetPick {
    let rays: Vec<(&'static str, f64)> = PRESETS
        .iter()
        .map(|(name, model, _)| {
            let macs = model().train_macs_per_ray().max(1) as f64;
            (*name, macs_per_s.max(0.0) * seconds.max(0.0) / macs)
        })
        .collect();
    let preset = rays
        .iter()
        .find(|(_, r)| *r >= PICK_RAYS)
        .map(|r| r.0)
        .unwrap_or(DEFAULT_PRESET);
    PresetPick {
        preset,
        macs_per_s,
        rays,
        probe_seconds: None,
    }
}

/// Measures this device's training arithmetic with the smallest preset (one automatic chunk
/// of synthetic rays to compile and size the chunk, then one timed chunk of about
/// [`crate::nerf::train_step::CHUNK_SECONDS`]) and picks the preset for `minutes` of training
/// ([`pick_for`]), on the MLP path the run would take (`mlp`, as [`super::LoopOptions::mlp`]).
pub fn pick_preset(ctx: &Context, minutes: f64, mlp: MlpChoice) -> Result<PresetPick, RenderError> {
    let t0 = Instant::now();
    let cfg = TrainConfig::preset(DEFAULT_PRESET).expect("a listed preset");
    let mut trainer = Trainer::with_options(ctx, &init_model(&cfg), cfg.numeric, mlp)?;
    let timed = |trainer: &mut Trainer| -> Result<(usize, f64), RenderError> {
        let n = trainer.chunk_rays(usize::MAX);
        let side = (n as f64).sqrt().ceil() as usize;
        let rays = crate::bench::timing_camera(side, side)
            .rays(cfg.min_depth)
            .slice(0, n);
        let target = vec![[0.5f32; 3]; n];
        let t = Instant::now();
        trainer.gradients(&rays, &target, Some(0))?;
        Ok((n, t.elapsed().as_secs_f64()))
    };
    // The first chunk compiles the kernels and times the chunk; the second is measured.
    timed(&mut trainer)?;
    let (n, seconds) = timed(&mut trainer)?;
    let macs_per_s = n as f64 * cfg.model.train_macs_per_ray() as f64 / seconds.max(1e-9);
    Ok(PresetPick {
        probe_seconds: Some(t0.elapsed().as_secs_f64()),
        ..pick_for(macs_per_s, minutes * 60.0)
    })
}

#[cfg(test)]
mod tests {
    use super::{pick_for, PICK_RAYS};
    use crate::model::ModelConfig;

    /// Multiply-adds per second that buy `preset` exactly PICK_RAYS rays in `seconds`.
    fn rate_for(model: ModelConfig, seconds: f64) -> f64 {
        PICK_RAYS * model.train_macs_per_ray() as f64 / seconds
    }

    /// This machine class (tiny ~150–350 rays/s) keeps tiny at fifteen and sixty minutes, as
    /// measured; a device whose budget buys small or paper PICK_RAYS rays gets them.
    #[test]
    fn the_budget_picks_the_largest_preset_that_sees_enough_rays() {
        let tiny = ModelConfig::tiny().train_macs_per_ray() as f64;
        for minutes in [5.0, 15.0, 60.0, 600.0] {
            assert_eq!(pick_for(350.0 * tiny, minutes * 60.0).preset, "tiny");
        }
        let s = 900.0;
        let small = rate_for(ModelConfig::small(), s);
        assert_eq!(pick_for(small, s).preset, "small");
        assert_eq!(pick_for(small * 0.999, s).preset, "tiny");
        let paper = rate_for(ModelConfig::paper(), s);
        assert_eq!(pick_for(paper, s).preset, "paper");
        assert_eq!(pick_for(paper * 0.999, s).preset, "small");
        // No time or no arithmetic: the smallest.
        assert_eq!(pick_for(paper, 0.0).preset, "tiny");
        assert_eq!(pick_for(0.0, s).preset, "tiny");
        let p = pick_for(small, s);
        assert_eq!(
            p.rays.iter().map(|r| r.0).collect::<Vec<_>>(),
            ["paper", "small", "tiny"]
        );
        assert!((p.rays[1].1 - PICK_RAYS).abs() < 1e-3 * PICK_RAYS);
        assert!(p.describe().contains("preset `small`"), "{}", p.describe());
        assert!(!p.describe().contains("probe"), "{}", p.describe());
        let probed = super::PresetPick {
            probe_seconds: Some(4.9),
            ..p
        };
        assert!(
            probed.describe().contains("(probe 4.9 s)"),
            "{}",
            probed.describe()
        );
    }
}
