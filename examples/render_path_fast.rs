//! A camera path rendered the way `nerfpp render --path --fast` renders it, through the
//! library's API alone (`nerfpp::job`): a probe over the path picks the fastest knob sets
//! within 45 dB of the exact render, every frame checks itself against exact pixels and falls
//! back to a milder set where its bound misses the budget, the folder's frames record keeps a
//! re-run from mixing frames of other settings, and `render.json` holds each frame's check.
//!
//! `cargo run --example render_path_fast -- MODEL CAMERA_PATH OUT`; without arguments, the
//! built-in scene's camera path (6 frames of 32x24) with the bundled model into
//! `nerfpp-example/`. The device is the first (`NERFPP_DEVICE` picks another).

use std::path::{Path, PathBuf};

use nerfpp::job::{Event, JobError, PathRender, PathSummary, Progress};

/// The job's events, one line each on stderr.
struct Lines;

impl Progress for Lines {
    fn note(&self, line: &str) {
        eprintln!("{line}");
    }
    fn event(&self, e: &Event<'_>) {
        match e {
            Event::Probed(p) => eprintln!("{}", p.report()),
            Event::Frames { todo, skipped } => {
                eprintln!("{todo} frames to render, {skipped} already complete")
            }
            _ => {}
        }
    }
}

/// Renders the cameras of `path` with `model` into `out` in the fast mode (`fast` false: the
/// exact render), on `ctx`.
pub fn run(
    ctx: &nerfpp::gpu::Context,
    model: &Path,
    path: &Path,
    out: &Path,
    fast: bool,
) -> Result<PathSummary, JobError> {
    let mut job = PathRender::new(model, path, out);
    job.tuning.fast = fast;
    job.run(ctx, &Lines)
}

/// The built-in scene (6 path frames of 32x24) and the bundled model, written under `dir`: the
/// camera path's folder and the model file.
pub fn built_in(dir: &Path) -> Result<(PathBuf, PathBuf), Box<dyn std::error::Error>> {
    let opts = nerfpp::scene::synth::SynthOptions {
        width: 32,
        height: 24,
        n_train: 1,
        n_test: 1,
        n_path: 6,
        seed: 0,
    };
    let scene = dir.join("scene");
    nerfpp::scene::synth::write(&opts, &scene, &|_, _| {})?;
    let model = dir.join("model.safetensors");
    nerfpp::io::write_atomic(&model, nerfpp::job::demo::DEMO_MODEL)?;
    Ok((model, scene.join("camera_path")))
}

#[allow(dead_code)] // A test includes this file for `run` and `built_in`.
fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<PathBuf> = std::env::args_os().skip(1).map(PathBuf::from).collect();
    let (model, path, out) = match &args[..] {
        [m, p, o] => (m.clone(), p.clone(), o.clone()),
        [] => {
            let dir = PathBuf::from("nerfpp-example");
            let (m, p) = built_in(&dir)?;
            (m, p, dir.join("frames"))
        }
        _ => return Err("usage: render_path_fast [MODEL CAMERA_PATH OUT]".into()),
    };
    let desc = nerfpp::gpu::ContextDesc {
        device: std::env::var("NERFPP_DEVICE").ok(),
        ..Default::default()
    };
    let ctx = nerfpp::gpu::Context::new(&desc)?;
    let done = run(&ctx, &model, &path, &out, true)?;
    println!(
        "{} frames in {:.1} s ({:.2} s each, {:.0} rays/s) on {} -> {}",
        done.rendered,
        done.seconds,
        done.seconds_per_frame,
        done.rays_per_second,
        done.device,
        out.display()
    );
    if let Some((c, _)) = &done.checked {
        println!(
            "checked: {} frames, {} fell back, lowest estimated PSNR to exact {}; {}",
            c.frames,
            c.fell_back,
            c.min_psnr_estimate
                .map_or("-".into(), |x| format!("{x:.2} dB")),
            c.guarantee
        );
    }
    println!("per frame: {}", done.json.display());
    Ok(())
}
