//! The library's errors as the command line says them: every cause once (as anyhow's `{:#}`
//! prints them), a setting named by the flag that sets it.

use nerfpp::nerf::{RenderError, Setting};

/// The flag that sets `s` (a configuration field no flag sets: its own name).
pub fn flag(s: Setting) -> &'static str {
    match s {
        Setting::TileRays => "--tile-rays",
        Setting::SkipSpent => "--skip-spent",
        Setting::EarlyStop => "--early-stop",
        Setting::Segment => "--segment",
        Setting::EmptyBelow => "--empty-below",
        Setting::EmptyBelowBg => "--empty-below-bg",
        Setting::EmptyGrid => "--empty-grid",
        Setting::AdaptiveSamples => "--adaptive-samples",
        Setting::CoarseLattice => "--coarse-lattice",
        Setting::MinPsnr => "--min-psnr",
        Setting::Mlp => "--mlp",
        Setting::MlpSpt => "--mlp-spt",
        Setting::MlpAcc => "--mlp-acc",
        Setting::MlpUnroll => "--mlp-unroll",
        Setting::Rays => "--rays",
        Setting::TrainChunk => "--train-chunk",
        Setting::Lr => "--lr",
        Setting::Iters => "--iters",
        Setting::Minutes => "--minutes",
        Setting::Grid => "--grid",
        Setting::GridEvery => "--grid-every",
        Setting::GridAlpha => "--grid-alpha",
        Setting::Resume => "--resume",
        Setting::Config(field) => field,
    }
}

/// `e` and its causes, joined as `{:#}` joins them, with the library's settings named by
/// their flags.
pub fn describe(e: &anyhow::Error) -> String {
    e.chain()
        .map(|c| match c.downcast_ref::<RenderError>() {
            Some(r) => render_error(r),
            None => c.to_string(),
        })
        .collect::<Vec<_>>()
        .join(": ")
}

fn render_error(e: &RenderError) -> String {
    match e {
        RenderError::Setting {
            setting,
            value,
            why,
        } if value.is_empty() => format!("{}: {why}", flag(*setting)),
        RenderError::Setting {
            setting,
            value,
            why,
        } => format!("{} {value}: {why}", flag(*setting)),
        RenderError::Frame { name, cause } => format!("camera `{name}`: {}", render_error(cause)),
        other => other.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_setting_is_named_by_its_flag_and_every_cause_once() {
        let e = anyhow::Error::from(RenderError::setting(
            Setting::TileRays,
            0,
            "a tile needs at least one ray",
        ))
        .context("model.safetensors");
        assert_eq!(
            describe(&e),
            "model.safetensors: --tile-rays 0: a tile needs at least one ray"
        );
        // The library says it by its own name.
        assert_eq!(
            format!("{e:#}"),
            "model.safetensors: tile_rays 0: a tile needs at least one ray"
        );
        let framed = anyhow::Error::from(RenderError::Frame {
            name: "0003".into(),
            cause: Box::new(RenderError::setting(Setting::Resume, "", "kept")),
        });
        assert_eq!(describe(&framed), "camera `0003`: --resume: kept");
        let plain = anyhow::anyhow!("plain").context("outer");
        assert_eq!(describe(&plain), format!("{plain:#}"));
    }
}
