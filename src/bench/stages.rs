//! Throughput measurement shared by `nerfpp bench` and `benches/`: the timing camera, the
//! forward timing, and the per-stage GPU time table.

use std::time::Instant;

use crate::model::{Model, Volume};
use crate::nerf::{RenderError, RenderOptions, Renderer};
use crate::rays::{Camera, Rays};

/// The camera of the official timing run (`oracle/timing.json`): 64x64 pinhole, f = 64,
/// centre (0.2, −0.3, 0.1) inside the unit sphere.
pub fn timing_camera(width: usize, height: usize) -> Camera {
    let f = 64.0 * width as f64 / 64.0;
    Camera {
        width,
        height,
        intrinsics: [
            [f, 0.0, width as f64 / 2.0, 0.0],
            [0.0, f, height as f64 / 2.0, 0.0],
            [0.0, 0.0, 1.0, 0.0],
            [0.0, 0.0, 0.0, 1.0],
        ],
        c2w: [
            [
                0.9701424837112427,
                0.02919785864651203,
                -0.24077171087265015,
                0.2,
            ],
            [
                0.24253562092781067,
                -0.11679143458604813,
                0.9630868434906006,
                -0.3,
            ],
            [0.0, -0.9927271604537964, -0.12038585543632507, 0.1],
            [0.0, 0.0, 0.0, 1.0],
        ],
    }
}

/// One throughput measurement.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Throughput {
    pub rays: usize,
    pub seconds: f64,
    pub rays_per_s: f64,
    /// MLP evaluations per ray over all levels and both volumes.
    pub mlp_evals_per_ray: usize,
    /// Achieved MLP arithmetic (2 FLOP per multiply-accumulate).
    pub mlp_gflops: f64,
}

/// Multiply-accumulates of the MLPs for one ray of a render with `opts`: without the background volume if it is left out,
/// without the colour branches of the levels before the last unless all are returned, and
/// without the coarse levels' foreground where a density lattice stands in for it.
pub fn macs_per_ray_with(model: &Model, opts: &RenderOptions) -> usize {
    let c = &model.config;
    let levels = c.cascade_samples.len();
    let volumes: &[Volume] = if opts.background_pass(c) {
        &Volume::ALL
    } else {
        &[Volume::Fg]
    };
    (0..levels)
        .map(|m| {
            let colour = opts.all_levels || m + 1 == levels;
            // A density lattice stands in for the coarse levels' foreground MLP.
            let lattice = |v: Volume| opts.lattice_at(m, levels) && v == Volume::Fg;
            let per_eval: usize = volumes
                .iter()
                .filter(|&&v| !lattice(v))
                .map(|&v| c.macs_sigma(v) + if colour { c.macs_colour() } else { 0 })
                .sum();
            c.samples_at(m) * per_eval
        })
        .sum()
}

/// Renders `rays` once to warm up, then `repeats` times; reports the median.
pub fn forward(
    renderer: &mut Renderer,
    model: &Model,
    rays: &Rays,
    opts: &RenderOptions,
    repeats: usize,
) -> Result<Throughput, RenderError> {
    forward_kept(renderer, model, rays, opts, repeats).map(|(t, _)| t)
}

/// [`forward`], with the warm-up's output (every timed render gives the same).
pub fn forward_kept(
    renderer: &mut Renderer,
    model: &Model,
    rays: &Rays,
    opts: &RenderOptions,
    repeats: usize,
) -> Result<(Throughput, crate::output::RenderOutput), RenderError> {
    let out = renderer.render(rays, opts)?;
    let mut times = Vec::new();
    for _ in 0..repeats.max(1) {
        let t = Instant::now();
        renderer.render(rays, opts)?;
        times.push(t.elapsed().as_secs_f64());
    }
    times.sort_by(f64::total_cmp);
    let seconds = times[times.len() / 2];
    let c = &model.config;
    let evals = if opts.background_pass(c) { 2 } else { 1 }
        * (0..c.cascade_samples.len())
            .map(|m| c.samples_at(m))
            .sum::<usize>();
    let t = Throughput {
        rays: rays.len(),
        seconds,
        rays_per_s: rays.len() as f64 / seconds,
        mlp_evals_per_ray: evals,
        mlp_gflops: 2.0 * macs_per_ray_with(model, opts) as f64 * rays.len() as f64 / seconds / 1e9,
    };
    Ok((t, out))
}

/// One row of the per-stage table: GPU time of one stage over one timed piece of work.
#[derive(Clone, Debug, serde::Serialize)]
pub struct StageRow {
    pub stage: String,
    pub seconds: f64,
    /// Fraction of the wall time.
    pub share: f64,
    pub commands: u64,
}

/// The profile's stages as rows, plus a `host` row for the wall time outside GPU commands.
pub fn stage_rows(profile: &crate::gpu::Profile, wall: f64) -> Vec<StageRow> {
    let host = (wall - profile.total_seconds()).max(0.0);
    let mut rows: Vec<StageRow> = profile
        .stages
        .iter()
        .map(|(k, v)| StageRow {
            stage: k.clone(),
            seconds: v.seconds,
            share: v.seconds / wall,
            commands: v.commands,
        })
        .collect();
    rows.push(StageRow {
        stage: "host (outside GPU commands)".into(),
        seconds: host,
        share: host / wall,
        commands: 0,
    });
    rows
}

/// Prints the stage table (header and one line per row).
pub fn print_stage_rows(rows: &[StageRow]) {
    println!(
        "{:<28} {:>10} {:>7} {:>9}",
        "stage", "seconds", "share", "commands"
    );
    for r in rows {
        println!(
            "{:<28} {:>10.4} {:>6.1}% {:>9}",
            r.stage,
            r.seconds,
            100.0 * r.share,
            r.commands
        );
    }
}
