//! The library's errors as the command line says them: every cause once (as anyhow's `{:#}`
//! prints them), a setting named by the flag that sets it.

use nerfpp::gpu::GpuError;
use nerfpp::job::JobError;
use nerfpp::nerf::{RenderError, Setting};
use nerfpp::scene::dataset::DatasetError;
use nerfpp::video::VideoError;

/// The flag that sets `s` (a configuration field no flag sets: its own name).
pub fn flag(s: Setting) -> &'static str {
    match s {
        Setting::TileRays => "--tile-rays",
        Setting::SpentBelow => "--skip-spent",
        Setting::StopBelow => "--early-stop",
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
        Setting::SumGroups => "--sum-groups",
        Setting::Devices => "--devices",
        Setting::Lr => "--lr",
        Setting::Iters => "--iters",
        Setting::Minutes => "--minutes",
        Setting::Grid => "--grid",
        Setting::GridEvery => "--grid-every",
        Setting::GridAlpha => "--grid-alpha",
        Setting::Resume => "--resume",
        Setting::Samples => "--samples",
        Setting::Outputs => "--outputs",
        Setting::Size => "--width/--height",
        Setting::Scale => "--scale",
        Setting::Shard => "--shard",
        Setting::Frames => "--frames",
        Setting::Preset => "--preset",
        Setting::Config(field) => field,
    }
}

/// `e` and its causes, joined as `{:#}` joins them, with the library's settings named by
/// their flags, and what the command line offers to do about it (the library's messages name
/// no flags).
pub fn describe(e: &anyhow::Error) -> String {
    let text = e
        .chain()
        .map(|c| {
            if let Some(j) = c.downcast_ref::<JobError>() {
                return job_error(j);
            }
            if let Some(r) = c.downcast_ref::<RenderError>() {
                return render_error(r);
            }
            match c.downcast_ref::<VideoError>() {
                // A path file's own rate is checked where it is read: this one is the flag's.
                Some(VideoError::Fps(_)) => format!("--fps {c}"),
                _ => c.to_string(),
            }
        })
        .collect::<Vec<_>>()
        .join(": ");
    match e.chain().find_map(advice) {
        Some(advice) => format!("{text}. {advice}"),
        None => text,
    }
}

/// A job's error with its settings named by their flags.
fn job_error(e: &JobError) -> String {
    match e {
        JobError::In { what, cause } => format!("{what}: {}", job_error(cause)),
        JobError::Render(r) => render_error(r),
        other => other.to_string(),
    }
}

/// What a user can do about `e`, in the command line's terms.
fn advice(e: &(dyn std::error::Error + 'static)) -> Option<&'static str> {
    if let Some(j) = e.downcast_ref::<JobError>() {
        return j.layer().and_then(advice);
    }
    if let Some(g) = e.downcast_ref::<GpuError>() {
        return gpu_advice(g);
    }
    if let Some(d) = e.downcast_ref::<DatasetError>() {
        return Some(match d {
            DatasetError::OutsideSphere { .. } => {
                "Import the capture with --normalize (or a smaller --target-radius)"
            }
            DatasetError::UnknownFormat { .. } => "Name it with --format",
            DatasetError::TransformOfNoCameraPath { .. } => {
                "--path-transform and --path-scene apply to nerfstudio camera paths only"
            }
            DatasetError::OverImageBudget { .. } => {
                "Downscale the capture (nerfpp import --downscale N), use fewer views, or raise the budget with NERFPP_IMAGE_PIXELS=N"
            }
            _ => return None,
        });
    }
    if let Some(f) = e.downcast_ref::<nerfpp::frames_record::FramesError>() {
        return match f {
            nerfpp::frames_record::FramesError::OtherKey { .. } => Some("Pass --force (or --overwrite) to render them again with this model and these settings, or render into another folder"),
            _ => None,
        };
    }
    if let Some(nerfpp::io::staged::StagedError::NotEmpty(_)) =
        e.downcast_ref::<nerfpp::io::staged::StagedError>()
    {
        return Some("Pass --overwrite to replace it whole, or write to another folder");
    }
    match e.downcast_ref::<RenderError>()? {
        RenderError::Gpu(g) => gpu_advice(g),
        RenderError::RunExists { .. } => {
            Some("Pass --resume to continue it, or train into another folder")
        }
        _ => None,
    }
}

/// What a user can do about a GPU failure, in the command line's terms.
fn gpu_advice(e: &GpuError) -> Option<&'static str> {
    Some(match e {
        GpuError::Timeout(_) => "NERFPP_GPU_TIMEOUT_S sets the limit; on a slow device use a smaller --tile-rays (render) or --train-chunk (train)",
        GpuError::DeviceLost { .. } => "Re-run; if it recurs, use a smaller --tile-rays or --rays (shorter submissions), or another device (--device)",
        GpuError::OutOfDeviceMemory { .. } => "Use a smaller --tile-rays (render, eval, bench) or --train-chunk (train), or another device (--device)",
        _ => return None,
    })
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

    #[test]
    fn a_failure_gets_the_command_lines_advice_and_the_library_says_none() {
        let lost = GpuError::DeviceLost {
            call: "vkQueueSubmit",
        };
        assert!(!lost.to_string().contains("--"), "{lost}");
        let e = anyhow::Error::from(RenderError::Gpu(lost)).context("frame 0003");
        let d = describe(&e);
        assert!(
            d.starts_with("frame 0003: the Vulkan device was lost in vkQueueSubmit"),
            "{d}"
        );
        assert!(d.ends_with("or another device (--device)"), "{d}");
        let t = anyhow::Error::from(GpuError::Timeout(std::time::Duration::from_secs(2)));
        assert!(describe(&t).contains("NERFPP_GPU_TIMEOUT_S sets the limit"));
        let m = GpuError::OutOfDeviceMemory { what: "x".into() };
        let run = RenderError::RunExists {
            path: "runs/a".into(),
            holds: "a checkpoint",
        };
        assert!(!run.to_string().contains("--"), "{run}");
        assert_eq!(
            describe(&anyhow::Error::from(run)),
            "runs/a: already holds a training run (a checkpoint). Pass --resume to continue it, or train into another folder"
        );
        let unknown = DatasetError::UnknownFormat {
            path: "scans/x".into(),
        };
        assert!(!unknown.to_string().contains("--"), "{unknown}");
        assert!(describe(&anyhow::Error::from(unknown).context("import"))
            .ends_with(". Name it with --format"));
        assert!(!m.to_string().contains("--tile-rays"));
        assert!(describe(&anyhow::Error::from(m)).contains("--tile-rays"));
    }
}
