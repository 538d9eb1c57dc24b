//! The library's job events ([`nerfpp::job::Event`]) as the command line says them, on
//! stderr: the probe, the grids, the plan's choices, the plots.

use nerfpp::job::Event;

/// The line an event prints (None: it prints none; the probe's steps redraw one line).
pub fn line(e: &Event<'_>) -> Option<String> {
    Some(match e {
        Event::ProbeStarted { sets, rays, frames_probed, frames, share, budget } => format!(
            "--fast: probing {sets} knob sets on {rays} rays from {frames_probed} of the {frames} frames (about {:.0} % of the exact job), budget ≥ {budget} dB PSNR to the exact render ...",
            100.0 * share
        ),
        Event::Probed(p) => p.report(),
        Event::GridsBuilding { fg_cells, bg_cells, thresholds, opacity } => format!(
            "building occupancy grids ({fg_cells}³ fg, {bg_cells}⁴ bg cells, σ < {} fg, {} bg: opacity α < {:.2e} over a fg cell edge, {:.2e} over a bg 1/r bin) ...",
            thresholds[0], thresholds[1], opacity[0], opacity[1]
        ),
        Event::GridsBuilt { seconds, fg_occupied, bg_occupied } => format!(
            "occupancy grids built in {seconds:.1} s: last level {:.0} % of the fg cells, {:.0} % of the bg cells occupied",
            100.0 * fg_occupied,
            100.0 * bg_occupied
        ),
        Event::LatticesBuilding { cells } => {
            format!("building the coarse levels' density lattices ({cells}³ cells) ...")
        }
        Event::LatticesBuilt { seconds } => format!("density lattices built in {seconds:.1} s"),
        Event::TimeBudget { seconds, knobs, predicted } => format!(
            "--seconds-per-frame {seconds}: {} (predicted {predicted:.3} s per frame{})",
            knobs.flags(),
            if predicted > seconds { "; no knob set fits, this is the fastest" } else { "" }
        ),
        Event::Exact { by_time: true } => {
            "--seconds-per-frame: the exact render fits; rendering the job exactly".into()
        }
        Event::Exact { by_time: false } => {
            "--fast: no knob set pays on this job; rendering it exactly".into()
        }
        Event::Plot { path, has_font } => format!(
            "quality against time: {}{}",
            path.display(),
            no_font(*has_font)
        ),
        Event::ProbeStep { .. } | Event::Scored { .. } | Event::Frames { .. } | Event::PassFrame { .. } => {
            return None
        }
    })
}

/// What a plot without its text says: which variable gives it a font.
pub fn no_font(has_font: bool) -> &'static str {
    if has_font {
        ""
    } else {
        " (no TrueType font found: drawn without text; set NERFPP_FONT)"
    }
}

/// The probe's steps: `knob set i/n` redrawn on one line, then a newline.
fn probe_step(done: usize, of: usize) {
    if done < of {
        eprint!("\r  knob set {}/{of} ", done + 1);
    } else {
        eprintln!();
    }
}

/// A job's events on stderr, one line each (no bars).
pub struct Stderr;

impl nerfpp::job::Progress for Stderr {
    fn note(&self, l: &str) {
        eprintln!("{l}");
    }
    fn event(&self, e: &Event<'_>) {
        say(e);
    }
}

/// Prints `e` on stderr as [`Stderr`] does.
pub fn say(e: &Event<'_>) {
    match e {
        Event::ProbeStep { done, of } => probe_step(*done, *of),
        e => {
            if let Some(l) = line(e) {
                eprintln!("{l}");
            }
        }
    }
}
