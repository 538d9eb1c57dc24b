//! `--fast`: the fastest set of approximations whose measured error stays within a budget.
//!
//! A *probe* — a few hundred to a few thousand rays spread over the job — is rendered
//! exactly and with each knob set of [`candidates`] (early ray termination, known-empty space,
//! the coarse level's density lattice, per-ray importance counts); each is timed after a warm-up (pipelines compiled,
//! grids built) and compared with the exact render, timed before and after the sets (a device
//! whose speed drifts is compared at the exact time interpolated to each set's place). The
//! fastest set whose PSNR to the exact render is at or above the budget wins (sets within
//! [`SPEED_TIE`] of the fastest count as equally fast, and the one with the least MLP work
//! among them wins);
//! where none is, the exact render does. The error budget is measured on the probe, never
//! promised for the rest of the job, and the probe's figures go into the job's summary.

pub use crate::nerf::probe_rays::{
    grid_for_job, path_probe, path_probe_pixels, probe_size, GRID_SHARE, MIN_PROBE_RAYS,
    PROBE_FRAMES, PROBE_RAYS, PROBE_SHARE,
};
use crate::nerf::{RenderError, RenderOptions, Renderer, Setting};
use crate::rays::Rays;

/// Default error budget: PSNR to the exact render, in dB. An error of RMS e on top of a render
/// whose error to the ground truth is RMS E costs 10·log10(1 + e²/E²) dB against the truth: at
/// 45 dB (e = 0.0056) that is ≤ 0.1 dB for renders of up to ~32 dB PSNR to the truth, where 40
/// dB would cost 0.17 dB at 26 dB (measured: a 40.3 dB knob set lost 0.27 dB on the demo path).
pub const DEFAULT_MIN_PSNR: f64 = 45.0;

/// Probe speed-ups within this factor of the fastest count as equally fast: the one with the
/// fewest MLP evaluations per ray is chosen among them. (On lavapipe a probe's timings move by
/// 15–30 % with the VM's speed, which the exact render's two timings follow only roughly: one
/// 64+128 probe timed the exact render at 12.7 s before the sets and 7.1 s after.)
pub const SPEED_TIE: f64 = 1.15;

/// Checks an error budget (`--min-psnr`).
pub fn check_budget(min_psnr: f64) -> Result<(), RenderError> {
    if !(min_psnr > 0.0 && min_psnr.is_finite()) {
        return Err(RenderError::setting(
            Setting::MinPsnr,
            min_psnr,
            "an error budget in dB of PSNR to the exact render, > 0 and finite",
        ));
    }
    Ok(())
}

/// One set of approximations (the knobs of [`RenderOptions`] a probe varies).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Knobs {
    /// [`RenderOptions::stop_below`] (early ray termination; 0: off).
    pub early_stop: f32,
    /// [`RenderOptions::segment`].
    pub segment: u32,
    /// [`RenderOptions::empty_below`] (known-empty space; 0: off).
    pub empty_below: f32,
    /// The background grid's threshold ([`RenderOptions::empty_below_bg`], resolved).
    pub empty_below_bg: f32,
    /// [`RenderOptions::empty_grid`].
    pub empty_grid: u32,
    /// [`RenderOptions::coarse_lattice`] (at `empty_grid` cells per axis).
    pub coarse_lattice: bool,
    /// [`RenderOptions::adaptive`] (per-ray importance counts; 0: off).
    pub adaptive: f32,
    /// Image-space interpolation's tolerance ([`crate::nerf::pixel_interp`]; 0: off): a
    /// knob of a whole frame, not of a ray, so [`Knobs::render`] applies it and
    /// [`Knobs::apply`] cannot.
    pub pixel_interp: f32,
}

impl Knobs {
    /// No approximation (the default options' knobs).
    pub fn exact() -> Knobs {
        Knobs::of(&RenderOptions::default())
    }

    /// The knobs `opts` sets.
    pub fn of(opts: &RenderOptions) -> Knobs {
        Knobs {
            early_stop: opts.stop_below,
            segment: opts.segment,
            empty_below: opts.empty_below,
            empty_below_bg: opts.empty_thresholds()[1],
            empty_grid: opts.empty_grid,
            coarse_lattice: opts.coarse_lattice,
            adaptive: opts.adaptive,
            pixel_interp: 0.0,
        }
    }

    /// These knobs with image-space interpolation at `tol`.
    pub fn interpolated(self, tol: f32) -> Knobs {
        Knobs {
            pixel_interp: tol,
            ..self
        }
    }

    /// `camera`'s frame rendered with these knobs over `base`: through
    /// [`crate::nerf::pixel_interp::render`] where [`Knobs::pixel_interp`] is set, else one
    /// render of its rays. Returns the render and the rays it traced.
    pub fn render(
        &self,
        r: &mut Renderer,
        camera: &crate::rays::Camera,
        min_depth: f32,
        base: &RenderOptions,
        progress: &dyn Fn(usize, usize),
    ) -> Result<(crate::output::RenderOutput, usize), RenderError> {
        let opts = self.apply(base);
        if self.pixel_interp > 0.0 {
            crate::nerf::pixel_interp::render(
                r,
                camera,
                min_depth,
                &opts,
                self.pixel_interp,
                progress,
            )
        } else {
            let rays = camera.rays(min_depth);
            crate::nerf::check_rays(&rays)?;
            Ok((r.render_with_progress(&rays, &opts, progress)?, rays.len()))
        }
    }

    /// `base` with these knobs.
    pub fn apply(&self, base: &RenderOptions) -> RenderOptions {
        RenderOptions {
            stop_below: self.early_stop,
            segment: self.segment,
            empty_below: self.empty_below,
            empty_below_bg: (self.empty_below > 0.0).then_some(self.empty_below_bg),
            empty_grid: self.empty_grid,
            coarse_lattice: self.coarse_lattice,
            adaptive: self.adaptive,
            ..base.clone()
        }
    }

    /// The flags that give these knobs.
    pub fn flags(&self) -> String {
        let mut f = Vec::new();
        if self.early_stop > 0.0 {
            f.push(format!(
                "--early-stop {} --segment {}",
                self.early_stop, self.segment
            ));
        }
        if self.empty_below > 0.0 {
            f.push(format!(
                "--empty-below {} --empty-below-bg {}",
                self.empty_below, self.empty_below_bg
            ));
        }
        if self.coarse_lattice {
            f.push("--coarse-lattice".into());
        }
        if self.empty_below > 0.0 || self.coarse_lattice {
            f.push(format!("--empty-grid {}", self.empty_grid));
        }
        if self.adaptive > 0.0 {
            f.push(format!("--adaptive-samples {}", self.adaptive));
        }
        if self.pixel_interp > 0.0 {
            f.push(format!("--pixel-interp {}", self.pixel_interp));
        }
        if f.is_empty() {
            "exact".into()
        } else {
            f.join(" ")
        }
    }

    /// The knobs of a [`Knobs::flags`] string (as render.json records them); None where a
    /// word is not one of those flags or a value does not parse.
    pub fn from_flags(flags: &str) -> Option<Knobs> {
        let mut k = Knobs::exact();
        if flags.trim() == "exact" {
            return Some(k);
        }
        let mut words = flags.split_whitespace();
        while let Some(w) = words.next() {
            if w == "--coarse-lattice" {
                k.coarse_lattice = true;
                continue;
            }
            let v: f32 = words.next()?.parse().ok()?;
            match w {
                "--early-stop" => k.early_stop = v,
                "--segment" => k.segment = v as u32,
                "--empty-below" => k.empty_below = v,
                "--empty-below-bg" => k.empty_below_bg = v,
                "--empty-grid" => k.empty_grid = v as u32,
                "--adaptive-samples" => k.adaptive = v,
                "--pixel-interp" => k.pixel_interp = v,
                _ => return None,
            }
        }
        Some(k)
    }
}

/// The knob sets a probe tries, mildest first; occupancy grids and density lattices of
/// `empty_grid` cells per axis.
pub fn candidates(empty_grid: u32) -> Vec<Knobs> {
    let stop = |early_stop: f32, segment: u32| Knobs {
        early_stop,
        segment,
        ..Knobs::exact()
    };
    let both = |early_stop: f32, empty_below: f32, empty_below_bg: f32| Knobs {
        early_stop,
        segment: 8,
        empty_below,
        empty_below_bg,
        empty_grid,
        coarse_lattice: false,
        adaptive: 0.0,
        pixel_interp: 0.0,
    };
    let lattice = |k: Knobs| Knobs {
        coarse_lattice: true,
        empty_grid,
        ..k
    };
    let adaptive = |samples: f32, k: Knobs| Knobs {
        adaptive: samples,
        ..k
    };
    // One grid resolution: its lattice σ is evaluated once, and each threshold (and the
    // coarse level's density lattice) re-reads it. The background's σ is per unit of 1/r,
    // whose intervals are short: it takes higher thresholds for the same error (measured on
    // the official-trained built-in-scene model: fg 0.1 with bg 2 left out 20 % more work than
    // bg 0.1 at 50.6 dB PSNR to exact). Per-ray importance counts cost little error at 32
    // (57.3–57.5 dB to exact at 16+32 with the grids and early stop, on two test views: an
    // opaque volume keeps all its samples); the density lattice errs more at 16+32 (40.7 dB) than at 64+128 (51.6 dB), so
    // each comes with and without it. Early termination alone is slower than the exact render
    // on foggy models (0.83x: its segments' dispatches cost more than it leaves out), so it
    // always comes with another knob.
    vec![
        adaptive(64.0, stop(0.01, 8)),
        both(0.01, 0.1, 1.0),
        adaptive(64.0, both(0.01, 0.1, 2.0)),
        adaptive(32.0, both(0.01, 0.1, 2.0)),
        adaptive(32.0, lattice(stop(0.01, 8))),
        adaptive(64.0, lattice(both(0.01, 0.1, 2.0))),
        adaptive(32.0, lattice(both(0.01, 0.1, 2.0))),
    ]
}

/// One knob set's figures on the probe.
#[derive(Clone, Debug, serde::Serialize)]
pub struct ProbeRow {
    pub knobs: Knobs,
    pub flags: String,
    pub seconds: f64,
    pub rays_per_s: f64,
    /// The exact render's time at this row, interpolated between its timings before and after
    /// the rows ([`Probe::exact_seconds`], [`Probe::exact_seconds_after`]), over this time.
    pub speedup: f64,
    /// PSNR of its colours to the exact render's (dB; infinite where equal).
    pub psnr_to_exact: f64,
    /// PSNR of its colours to the probed views' images (dB), where the job has them
    /// ([`choose_with_truth`]).
    pub psnr_to_truth: Option<f64>,
    pub max_abs_error: f64,
    pub mlp_evals_per_ray: f64,
    /// Seconds spent building its occupancy grids and density lattices (once per job, not in
    /// `seconds`).
    pub grid_seconds: f64,
    pub within_budget: bool,
}

/// What a probe measured and chose.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Probe {
    pub rays: usize,
    pub min_psnr: f64,
    /// The exact render's time before the knob sets' rows, and again after them: the
    /// device's speed may drift during a probe (this platform's does, by up to 2×), so each
    /// row is compared with the exact time interpolated to its place between the two.
    pub exact_seconds: f64,
    pub exact_seconds_after: f64,
    pub exact_rays_per_s: f64,
    pub exact_mlp_evals_per_ray: f64,
    /// The exact render's PSNR to the probed views' images, where the job has them.
    pub exact_psnr_to_truth: Option<f64>,
    pub rows: Vec<ProbeRow>,
    /// The knob set chosen ([`Knobs::exact`] where none stayed within the budget).
    pub chosen: Knobs,
    pub chosen_flags: String,
    /// Its probe speed-up over the exact render (its row's [`ProbeRow::speedup`]; 1: exact).
    pub speedup: f64,
    /// Wall-clock seconds the whole probe took.
    pub probe_seconds: f64,
}

/// For a time budget: the mildest of the probe's sets (and the exact render) whose predicted
/// seconds per frame of `frame_rays` rays fit `seconds`, where a set's time is the frame at its
/// probe rate plus `check_rays` at the exact rate (the exact render needs no check). Milder
/// means a higher PSNR to exact on the probe (the exact render first). Where none fits, the
/// fastest. Returns the set and its predicted seconds.
pub fn for_time(probe: &Probe, frame_rays: usize, check_rays: usize, seconds: f64) -> (Knobs, f64) {
    let exact_rate = probe.exact_rays_per_s.max(1e-9);
    // The exact rate at the rows' place (the device's speed drifts during a probe): each row's
    // rate is its speed-up over the interpolated exact time.
    let mut sets: Vec<(Knobs, f64, f64)> = vec![(
        Knobs::exact(),
        f64::INFINITY,
        frame_rays as f64 / exact_rate,
    )];
    for r in &probe.rows {
        let t =
            frame_rays as f64 / (exact_rate * r.speedup.max(1e-9)) + check_rays as f64 / exact_rate;
        sets.push((r.knobs, r.psnr_to_exact, t));
    }
    sets.sort_by(|a, b| b.1.total_cmp(&a.1));
    if let Some(&(k, _, t)) = sets.iter().find(|s| s.2 <= seconds) {
        return (k, t);
    }
    let &(k, _, t) = sets
        .iter()
        .min_by(|a, b| a.2.total_cmp(&b.2))
        .expect("the exact render is a set");
    (k, t)
}

/// Renders `rays` with `opts` once to warm up (pipelines compiled, grids built) and once
/// timed; returns the last level's colours, the seconds and the MLP evaluations per ray.
fn timed(
    r: &mut Renderer,
    rays: &Rays,
    opts: &RenderOptions,
) -> Result<(Vec<[f64; 3]>, f64, f64), RenderError> {
    r.render(&rays.slice(0, rays.len().min(64)), opts)?;
    let t = std::time::Instant::now();
    let mut out = r.render(rays, opts)?;
    let secs = t.elapsed().as_secs_f64();
    let evals = out.mlp_evals_per_ray();
    Ok((out.levels.pop().expect("a level").rgb, secs, evals))
}

/// Probes every knob set of `candidates` on `rays` against the exact render with `base` (whose
/// own knobs are ignored), and returns the options of the fastest set within `min_psnr`
/// together with the figures. `progress(i, n)` follows the knob sets.
pub fn choose(
    r: &mut Renderer,
    rays: &Rays,
    base: &RenderOptions,
    min_psnr: f64,
    candidates: &[Knobs],
    progress: &dyn Fn(usize, usize),
) -> Result<(RenderOptions, Probe), RenderError> {
    choose_with_truth(r, rays, None, base, min_psnr, candidates, progress)
}

/// [`choose`], and where `truth` holds the ground-truth colour of each probe ray (from the
/// images of the probed views), every set's PSNR to it as well ([`ProbeRow::psnr_to_truth`],
/// [`Probe::exact_psnr_to_truth`]): the probe's error against the truth, next to its time.
pub fn choose_with_truth(
    r: &mut Renderer,
    rays: &Rays,
    truth: Option<&[[f64; 3]]>,
    base: &RenderOptions,
    min_psnr: f64,
    candidates: &[Knobs],
    progress: &dyn Fn(usize, usize),
) -> Result<(RenderOptions, Probe), RenderError> {
    if truth.is_some_and(|t| t.len() != rays.len()) {
        return Err(RenderError::Mismatch {
            what: "ground-truth colours of the probe's rays",
            got: truth.map_or(0, <[_]>::len),
            want: rays.len(),
        });
    }
    let to_truth = |rgb: &[[f64; 3]]| -> Result<Option<f64>, RenderError> {
        truth
            .map(|t| crate::metrics::psnr(rgb, t, None))
            .transpose()
            .map_err(RenderError::from)
    };
    check_budget(min_psnr)?;
    let t0 = std::time::Instant::now();
    let exact_opts = Knobs::exact().apply(base);
    let (exact, exact_s, exact_evals) = timed(r, rays, &exact_opts)?;
    let exact_psnr_to_truth = to_truth(&exact)?;
    let mut rows = Vec::new();
    for (i, k) in candidates.iter().enumerate() {
        progress(i, candidates.len());
        let o = k.apply(base);
        let tg = std::time::Instant::now();
        if o.empty_below > 0.0 {
            r.occupancy(o.empty_grid, o.empty_thresholds())?;
        }
        if o.coarse_lattice {
            r.density_lattices(o.empty_grid)?;
        }
        let grid_seconds = tg.elapsed().as_secs_f64();
        let (rgb, secs, evals) = timed(r, rays, &o)?;
        let psnr = crate::metrics::psnr(&rgb, &exact, None)?;
        let psnr_to_truth = to_truth(&rgb)?;
        let max = crate::metrics::max_abs_error(&rgb, &exact);
        rows.push(ProbeRow {
            knobs: *k,
            flags: k.flags(),
            seconds: secs,
            rays_per_s: rays.len() as f64 / secs,
            speedup: f64::NAN, // set below, against the exact time interpolated to this row
            psnr_to_exact: psnr,
            psnr_to_truth,
            max_abs_error: max,
            mlp_evals_per_ray: evals,
            grid_seconds,
            within_budget: psnr >= min_psnr,
        });
    }
    progress(candidates.len(), candidates.len());
    // The exact render again: row i of n is compared with the exact time interpolated to its
    // place, (i + 0.5) / n of the way from the first timing to the second.
    let (_, exact_after, _) = timed(r, rays, &exact_opts)?;
    let n = rows.len().max(1) as f64;
    for (i, row) in rows.iter_mut().enumerate() {
        let at = (i as f64 + 0.5) / n;
        row.speedup = (exact_s + (exact_after - exact_s) * at) / row.seconds;
    }
    let best = pick(&rows, exact_evals);
    let (chosen, speedup) = match best {
        Some(row) => (row.knobs, row.speedup),
        None => (Knobs::exact(), 1.0),
    };
    let probe = Probe {
        rays: rays.len(),
        min_psnr,
        exact_seconds: exact_s,
        exact_seconds_after: exact_after,
        exact_rays_per_s: rays.len() as f64 / exact_s,
        exact_mlp_evals_per_ray: exact_evals,
        exact_psnr_to_truth,
        rows,
        chosen,
        chosen_flags: chosen.flags(),
        speedup,
        probe_seconds: t0.elapsed().as_secs_f64(),
    };
    Ok((chosen.apply(base), probe))
}

/// The row a probe chooses: within the budget, faster than the exact render and doing less
/// MLP work than it; among those, the fastest — where sets within [`SPEED_TIE`] of the fastest
/// count as equally fast and the one with the fewest MLP evaluations per ray among them wins.
pub fn pick(rows: &[ProbeRow], exact_evals: f64) -> Option<&ProbeRow> {
    // A set that leaves no MLP work out cannot be faster than the exact render (it only adds
    // compaction): where its time says otherwise, that is the timer's noise.
    let eligible: Vec<&ProbeRow> = rows
        .iter()
        .filter(|row| row.within_budget && row.speedup > 1.0 && row.mlp_evals_per_ray < exact_evals)
        .collect();
    // Timings within SPEED_TIE of the fastest are not told apart (this VM's speed moves by
    // more than that within one probe); among those, the set that does the least MLP work —
    // a count, not a timing — wins.
    let fastest = eligible.iter().map(|r| r.speedup).fold(0.0, f64::max);
    eligible
        .into_iter()
        .filter(|r| r.speedup * SPEED_TIE >= fastest)
        .min_by(|a, b| {
            a.mlp_evals_per_ray
                .total_cmp(&b.mlp_evals_per_ray)
                .then(b.speedup.total_cmp(&a.speedup))
        })
}

impl Probe {
    /// The row the probe measured for `knobs`, if it measured them.
    pub fn row(&self, knobs: &Knobs) -> Option<&ProbeRow> {
        self.rows.iter().find(|r| r.knobs == *knobs)
    }

    /// The probe as a table (one line per knob set) and the choice.
    pub fn report(&self) -> String {
        let mut s = format!(
            "probe: {} rays, exact {:.3} s before the knob sets and {:.3} s after ({:.0} rays/s, {:.1} MLP evaluations per ray; speed-ups against the time interpolated between them), budget ≥ {} dB PSNR to exact\n",
            self.rays, self.exact_seconds, self.exact_seconds_after, self.exact_rays_per_s, self.exact_mlp_evals_per_ray, self.min_psnr
        );
        s += &format!(
            "  {:<72} {:>8} {:>9} {:>8} {:>9} {:>10}\n",
            "knobs", "seconds", "speed-up", "evals", "PSNR", "max |Δ|"
        );
        for r in &self.rows {
            s += &format!(
                "  {:<72} {:>8.3} {:>8.2}x {:>8.1} {:>9.2} {:>10.5}{}{}\n",
                r.flags,
                r.seconds,
                r.speedup,
                r.mlp_evals_per_ray,
                r.psnr_to_exact,
                r.max_abs_error,
                r.psnr_to_truth
                    .map(|t| format!("  {t:.2} dB to the images"))
                    .unwrap_or_default(),
                if r.within_budget { "" } else { "  over budget" }
            );
        }
        if let Some(t) = self.exact_psnr_to_truth {
            s += &format!("  the exact render: {t:.2} dB to the images on the probe's pixels\n");
        }
        s += &format!(
            "chosen: {} ({:.2}x on the probe; probe took {:.1} s)",
            self.chosen_flags, self.speedup, self.probe_seconds
        );
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(speedup: f64, evals: f64, within_budget: bool) -> ProbeRow {
        ProbeRow {
            knobs: Knobs {
                early_stop: 0.01,
                ..Knobs::exact()
            },
            flags: String::new(),
            seconds: 1.0 / speedup,
            rays_per_s: speedup,
            speedup,
            psnr_to_exact: 50.0,
            psnr_to_truth: None,
            max_abs_error: 0.0,
            mlp_evals_per_ray: evals,
            grid_seconds: 0.0,
            within_budget,
        }
    }

    /// Every candidate's flags (and the exact render's) read back to the same knobs; words
    /// that are not knob flags do not.
    #[test]
    fn flags_read_back_to_their_knobs() {
        let interpolated = candidates(32)
            .into_iter()
            .chain([Knobs::exact()])
            .map(|k| k.interpolated(0.08));
        for k in candidates(32)
            .into_iter()
            .chain([Knobs::exact()])
            .chain(interpolated)
        {
            assert_eq!(Knobs::from_flags(&k.flags()), Some(k), "{}", k.flags());
        }
        assert_eq!(Knobs::from_flags("--early-stop"), None);
        assert_eq!(Knobs::from_flags("--early-stop x"), None);
        assert_eq!(Knobs::from_flags("--samples 4"), None);
    }

    #[test]
    fn the_probe_picks_the_fastest_and_breaks_near_ties_by_mlp_work() {
        // 1.90x at 286 evaluations and 1.76x at 224 are within 15 %: less work wins.
        let rows = [
            row(1.90, 286.0, true),
            row(1.76, 224.0, true),
            row(1.3, 200.0, true),
        ];
        assert_eq!(pick(&rows, 512.0).expect("a pick").mlp_evals_per_ray, 224.0);
        // Outside the tie, the faster set wins whatever its work.
        let rows = [row(2.0, 286.0, true), row(1.6, 224.0, true)];
        assert_eq!(pick(&rows, 512.0).expect("a pick").speedup, 2.0);
        // Over the budget, not faster than exact, or no less work than exact: never.
        let rows = [
            row(3.0, 100.0, false),
            row(0.9, 100.0, true),
            row(1.5, 512.0, true),
        ];
        assert!(pick(&rows, 512.0).is_none());
    }
}
