//! The knob table (`nerfpp bench --knobs`): every approximation and setting of a render on one
//! frame of the timing camera, each row its time next to its error — PSNR to a reference with
//! four times the model's samples and to the model's exact render, the largest error, MLP
//! evaluations per ray. Times are the median of three renders after a warm-up of a few rays
//! (llvmpipe compiles a pipeline at its first dispatch, which is not what a knob costs).

use std::time::Instant;

use crate::gpu::Context;
use crate::model::{Model, NumericMode};
use crate::nerf::{BgPdf, MlpChoice, MlpTile, RenderError, RenderOptions, Renderer};
use crate::rays::Rays;

/// One row of the knob table.
#[derive(Clone, Debug, serde::Serialize)]
pub struct KnobRow {
    pub knob: String,
    pub seconds: f64,
    pub rays_per_s: f64,
    pub psnr_to_reference: f64,
    /// PSNR to the model's exact render (last level, its own sample counts); NaN for rows
    /// with other sample counts.
    pub psnr_to_exact: f64,
    pub max_abs_error: f64,
    /// MLP evaluations per ray, per cascade level and volume ([fg, bg]).
    pub mlp_evals_per_ray: Vec<[f64; 2]>,
}

/// The model with every level's sample count scaled by `f` (at least 3).
pub fn with_samples(model: &Model, f: f64) -> Model {
    let mut m = model.clone();
    m.config.cascade_samples = model
        .config
        .cascade_samples
        .iter()
        .map(|&n| ((n as f64 * f).round() as usize).max(3))
        .collect();
    m
}

/// The table being measured: the frame's rays, the reference and exact colours, the rows.
struct Table<'a> {
    ctx: &'a Context,
    model: &'a Model,
    rays: Rays,
    reference: Vec<[f64; 3]>,
    exact: Vec<[f64; 3]>,
    rows: Vec<KnobRow>,
}

/// A render's colours, median seconds and MLP evaluations per ray.
type Rendered = (Vec<[f64; 3]>, f64, Vec<[f64; 2]>);

/// Renders `rays` with `o`: a warm-up of a few rays, then the median of three renders. `r`: a
/// renderer that already holds what `o` needs built (its grids), else a new one.
fn timed(
    ctx: &Context,
    m: &Model,
    rays: &Rays,
    o: &RenderOptions,
    r: Option<Renderer>,
) -> Result<Rendered, RenderError> {
    let mut r = match r {
        Some(r) => r,
        None => Renderer::new(ctx, m, o)?,
    };
    r.render(&rays.slice(0, rays.len().min(8)), o)?;
    let mut times = Vec::new();
    let mut out = None;
    for _ in 0..3 {
        let t = Instant::now();
        out = Some(r.render(rays, o)?);
        times.push(t.elapsed().as_secs_f64());
    }
    times.sort_by(f64::total_cmp);
    let mut out = out.expect("rendered");
    let per_ray = |n: u64| n as f64 / rays.len().max(1) as f64;
    let evals = out.mlp_evals.iter().map(|e| e.map(per_ray)).collect();
    let rgb = out.levels.pop().ok_or(RenderError::NoLevel)?.rgb;
    Ok((rgb, times[1], evals))
}

impl Table<'_> {
    /// Measures one row: `m` rendered with `o` (on `r` where given).
    fn add(
        &mut self,
        name: String,
        m: &Model,
        o: &RenderOptions,
        r: Option<Renderer>,
    ) -> Result<(), RenderError> {
        let (rgb, secs, evals) = timed(self.ctx, m, &self.rays, o, r)?;
        let same_samples = m.config.cascade_samples == self.model.config.cascade_samples;
        self.rows.push(KnobRow {
            knob: name,
            seconds: secs,
            rays_per_s: self.rays.len() as f64 / secs,
            psnr_to_reference: crate::metrics::psnr(&rgb, &self.reference, None)?,
            psnr_to_exact: if same_samples {
                crate::metrics::psnr(&rgb, &self.exact, None)?
            } else {
                f64::NAN
            },
            max_abs_error: crate::metrics::max_abs_error(&rgb, &self.reference),
            mlp_evals_per_ray: evals,
        });
        Ok(())
    }

    /// Sample counts (half, the model's, twice) and the last level alone.
    fn samples(&mut self, base: &RenderOptions) -> Result<(), RenderError> {
        for f in [0.5, 1.0, 2.0] {
            let m = with_samples(self.model, f);
            let name = format!(
                "samples {:?}{}",
                m.config.cascade_samples,
                if f == 1.0 { " (model)" } else { "" }
            );
            self.add(name, &m, base, None)?;
        }
        // What `render`, `eval` and camera paths do: earlier levels only for their weights.
        let last = last_only(base);
        self.add(
            "last level only (coarse colour left out)".into(),
            self.model,
            &last,
            None,
        )
    }

    /// The approximations that leave work out: the background behind a spent foreground,
    /// empty space, the coarse level's density lattice, early ray termination, per-ray
    /// importance counts.
    fn approximations(&mut self, base: &RenderOptions) -> Result<(), RenderError> {
        let model = self.model;
        let last = last_only(base);
        for eps in [1e-2f32, 1e-1] {
            let o = RenderOptions {
                spent_below: eps,
                ..last.clone()
            };
            self.add(
                format!("skip bg behind spent fg (eps {eps})"),
                model,
                &o,
                None,
            )?;
        }
        // σ = 0 in grid cells where the model's σ stays below the threshold at every lattice
        // point, one cell of margin; fg and bg grids.
        for sigma in [0.1f32, 0.5, 2.0] {
            let o = RenderOptions {
                empty_below: sigma,
                ..last.clone()
            };
            let mut r = Renderer::new(self.ctx, model, &o)?;
            let t = Instant::now();
            let grid = r.occupancy(o.empty_grid, [sigma; 2])?;
            let built = t.elapsed().as_secs_f64();
            let l = model.config.cascade_samples.len() - 1;
            let (fg, bg) = (
                100.0 * grid.occupied_fraction(l),
                100.0 * grid.bg_occupied_fraction(l),
            );
            let name = format!(
                "last level, empty space σ < {sigma} (occupied: fg {fg:.0} %, bg {bg:.0} %; grids built in {built:.1} s)"
            );
            self.add(name, model, &o, Some(r))?;
        }
        // The fine samples move with the interpolated σ.
        let o = RenderOptions {
            coarse_lattice: true,
            ..last.clone()
        };
        let mut r = Renderer::new(self.ctx, model, &o)?;
        let t = Instant::now();
        r.density_lattices(o.empty_grid)?;
        let built = t.elapsed().as_secs_f64();
        let name = format!(
            "last level, coarse σ from a {}³ density lattice (built in {built:.1} s)",
            o.empty_grid
        );
        self.add(name, model, &o, Some(r))?;
        for (eps, segment) in [(0.01f32, 16u32), (0.01, 8), (0.02, 8), (0.05, 8)] {
            let o = RenderOptions {
                stop_below: eps,
                segment,
                ..last.clone()
            };
            let name = format!("last level, early stop ε {eps}, segments of {segment}");
            self.add(name, model, &o, None)?;
        }
        // Rays a volume hardly colours draw fewer importance samples there.
        for k in [16.0f32, 32.0, 64.0] {
            let o = RenderOptions {
                adaptive: k,
                ..last.clone()
            };
            let name = format!("last level, per-ray importance counts ⌈{k}·share⌉");
            self.add(name, model, &o, None)?;
        }
        Ok(())
    }

    /// `--fast`: the probe on this frame's rays picks the knobs; the row is their render.
    fn fast(&mut self, base: &RenderOptions, budget: f64) -> Result<(), RenderError> {
        let last = last_only(base);
        let mut r = Renderer::new(self.ctx, self.model, &last)?;
        let (o, probe) = crate::nerf::fast::choose(
            &mut r,
            &self.rays,
            &last,
            budget,
            &crate::nerf::fast::candidates(base.empty_grid),
            &|_, _| {},
        )?;
        let name = format!(
            "fast: the probe's choice (≥ {budget} dB to exact): {}",
            probe.chosen_flags
        );
        self.add(name, self.model, &o, Some(r))
    }

    /// Settings that change the speed, not the numbers (tiles, MLP tile shapes, the MLP path),
    /// and the ones that change the numbers on purpose (background pdf, numeric mode).
    fn settings(&mut self, base: &RenderOptions) -> Result<(), RenderError> {
        let model = self.model;
        for tile in [256usize, 1024] {
            let o = RenderOptions {
                tile_rays: tile,
                ..base.clone()
            };
            self.add(format!("tile {tile} rays"), model, &o, None)?;
        }
        // The smallest portable tile and every device family's default, less the one the
        // rows above already ran.
        let base_tile = MlpTile::resolve(base, self.ctx.info())?;
        let smallest = MlpTile {
            spt: 1,
            acc: 1,
            unroll: 1,
        };
        for tile in [smallest, MlpTile::LARGE, MlpTile::CHUNKED, MlpTile::GPU] {
            if tile == base_tile {
                continue;
            }
            let MlpTile { spt, acc, unroll } = tile;
            let o = RenderOptions {
                mlp_spt: spt,
                mlp_acc: acc,
                mlp_unroll: unroll,
                ..base.clone()
            };
            let name = format!(
                "MLP tile {spt} samples x {} outputs, unrolled by {unroll}",
                4 * acc
            );
            self.add(name, model, &o, None)?;
        }
        // The background-pdf quirk on its own: same model, numeric mode and sample budget.
        for (name, pdf) in [
            ("bg pdf mirrored (official quirk)", BgPdf::Mirrored),
            ("bg pdf correct", BgPdf::Correct),
        ] {
            let o = RenderOptions {
                bg_pdf: Some(pdf),
                ..base.clone()
            };
            let name = format!("{name}, {} numerics", base.numeric.name());
            self.add(name, model, &o, None)?;
        }
        if crate::nerf::coopmat::choose_shape(self.ctx.info()).is_some() {
            for (name, mlp) in [
                ("MLP portable fp32", MlpChoice::Portable),
                ("MLP cooperative matrix fp16", MlpChoice::Coopmat),
            ] {
                let o = RenderOptions {
                    mlp,
                    ..base.clone()
                };
                self.add(name.into(), model, &o, None)?;
            }
        }
        for mode in [NumericMode::Official, NumericMode::Robust] {
            let pdf = if mode == NumericMode::Official {
                "mirrored bg pdf"
            } else {
                "correct bg pdf"
            };
            let o = RenderOptions {
                numeric: mode,
                ..base.clone()
            };
            self.add(format!("numeric {} ({pdf})", mode.name()), model, &o, None)?;
        }
        Ok(())
    }
}

fn last_only(base: &RenderOptions) -> RenderOptions {
    RenderOptions {
        all_levels: false,
        ..base.clone()
    }
}

/// Measures the knob table on a `width`x`height` frame of the timing camera: `base` is the
/// render every row changes one thing of, `budget` the `--fast` row's error budget (dB).
pub fn knob_table(
    ctx: &Context,
    model: &Model,
    base: &RenderOptions,
    (width, height): (usize, usize),
    budget: f64,
) -> Result<Vec<KnobRow>, RenderError> {
    let rays = super::timing_camera(width, height).rays(1e-4);
    let (reference, _, _) = timed(ctx, &with_samples(model, 4.0), &rays, base, None)?;
    let (exact, _, _) = timed(ctx, model, &rays, &last_only(base), None)?;
    let mut table = Table {
        ctx,
        model,
        rays,
        reference,
        exact,
        rows: Vec::new(),
    };
    table.samples(base)?;
    table.approximations(base)?;
    table.fast(base, budget)?;
    table.settings(base)?;
    Ok(table.rows)
}
