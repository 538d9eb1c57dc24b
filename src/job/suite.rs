//! The benchmark suite that compares machines: a fixed set of cases (the official-trained tiny
//! model of the built-in scene and a paper-configuration model with seeded random weights,
//! each rendered exactly and in the fast mode), each timed on the same rays of the built-in
//! scene's camera path, written as one self-describing report ([`Report`]: the machine, its
//! driver, nerfpp's version and commit, the MLP path and tile, GFLOP/s and the share of the
//! device's multiply-add ceiling, rays/s, seconds per 1280x720 frame, PSNR to the exact
//! render); [`compare`] puts reports side by side and refuses reports of different suites.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::model::{Model, ModelConfig};
use crate::rays::Rays;
use crate::scene::synth::{self, SynthOptions};

use super::bench::MlpPath;
use super::progress::Progress;
use super::tuning::{renderer, RenderTuning};
use super::JobError;

/// The suite's name and version: reports compare only within one.
pub const SUITE: &str = "nerfpp-render-suite";
pub const SUITE_VERSION: u32 = 1;
/// The frame every case's time is extrapolated to.
pub const FRAME: (usize, usize) = (1280, 720);

/// One case of the suite, as a report states it (what two reports must agree on).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Case {
    pub name: String,
    /// The weights, in words.
    pub model: String,
    /// `exact`, or `fast` (the fastest knob set within the budget on the case's path).
    pub mode: String,
    /// The camera path frames the case's rays come from, and their size.
    pub frames: usize,
    pub size: (usize, usize),
    /// Rays timed (the last level returned, as a render's).
    pub rays: usize,
    /// The fast mode's budget (dB of PSNR to the exact render).
    pub budget: Option<f64>,
}

/// What one case measured.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct CaseResult {
    pub name: String,
    /// The knob set rendered (`exact`, or the fast mode's choice).
    pub knobs: String,
    pub mlp: MlpPath,
    pub seconds: f64,
    pub rays_per_second: f64,
    /// The MLPs' arithmetic (an exact case's; a fast case skips work, its rate is in rays/s).
    pub mlp_gflops: Option<f64>,
    /// `mlp_gflops` over the device's multiply-add ceiling.
    pub share_of_peak: Option<f64>,
    pub seconds_per_frame: f64,
    /// PSNR of the case's render to the exact render on the same rays (None: exact).
    pub psnr_to_exact: Option<f64>,
}

/// The machine a report was measured on.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Machine {
    pub device: String,
    pub kind: String,
    pub driver: String,
    pub api_version: String,
    /// The device's fp32 multiply-add ceiling (`alu_peak`), GFLOP/s.
    pub alu_peak_gflops: f64,
}

/// The nerfpp that measured it.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Build {
    pub version: String,
    /// The commit it was built from (`unknown` outside a git checkout).
    pub commit: String,
}

/// A suite's report.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Report {
    pub suite: String,
    pub suite_version: u32,
    /// The frame the seconds per frame are of.
    pub frame: (usize, usize),
    /// Timed renders per case (the median kept, after a warm-up): the figures' precision, not
    /// the work, so reports of other counts compare.
    pub repeats: usize,
    pub cases: Vec<Case>,
    pub machine: Machine,
    pub nerfpp: Build,
    pub results: Vec<CaseResult>,
}

/// The suite's cases: the official-trained tiny model of the built-in scene (bundled), and a
/// paper-configuration model with seeded random weights (fewer, smaller frames: its MLPs are
/// 30 times the work), each exact and fast.
pub fn cases() -> Vec<Case> {
    let mut out = Vec::new();
    for (model, frames, size, rays) in [
        (
            "official-trained tiny (the bundled demo model)",
            8,
            (64, 48),
            4096,
        ),
        (
            "paper configuration, seeded random weights (seed 0)",
            4,
            (32, 24),
            256,
        ),
    ] {
        let short = if model.starts_with("paper") {
            "paper"
        } else {
            "tiny"
        };
        for mode in ["exact", "fast"] {
            out.push(Case {
                name: format!("{short} {mode}"),
                model: model.into(),
                mode: mode.into(),
                frames,
                size,
                rays,
                budget: (mode == "fast").then_some(crate::nerf::fast::DEFAULT_MIN_PSNR),
            });
        }
    }
    out
}

/// The suite's model of `case`.
fn model_of(case: &Case) -> Result<Model, JobError> {
    Ok(if case.name.starts_with("paper") {
        Model::random(ModelConfig::paper(), 0)
    } else {
        super::demo::bundled_model()?
    })
}

/// The cameras of `case`: evenly spaced frames of the built-in scene's camera path at its size.
fn cameras_of(case: &Case) -> Vec<crate::rays::Camera> {
    let (w, h) = case.size;
    let scene = synth::cameras(&SynthOptions::default());
    let path = &scene.splits["camera_path"];
    crate::nerf::probe_rays::evenly_spaced(path.len(), case.frames)
        .into_iter()
        .map(|i| path[i].resized(w, h).camera())
        .collect()
}

/// `n` rays of `cams`, every s-th pixel from the middle of the first stride (not the probe's
/// stratified pick, so a fast case's error is not measured on the rays that chose it).
fn timed_rays(cams: &[crate::rays::Camera], n: usize) -> Rays {
    let mut all = Rays::default();
    for c in cams {
        let r = c.rays(1e-4);
        all.origin.extend(r.origin);
        all.dir.extend(r.dir);
        all.min_depth.extend(r.min_depth);
    }
    let s = (all.len() / n.max(1)).max(1);
    fn pick<T: Copy>(v: &[T], s: usize, n: usize) -> Vec<T> {
        v.iter().skip(s / 2).step_by(s).take(n).copied().collect()
    }
    Rays {
        origin: pick(&all.origin, s, n),
        dir: pick(&all.dir, s, n),
        min_depth: pick(&all.min_depth, s, n),
    }
}

/// Runs the suite on `ctx` (`repeats` timed renders per case), each case told to `progress`
/// as it starts (`case(i, n, name)`).
pub fn run(
    ctx: &crate::gpu::Context,
    repeats: usize,
    progress: &dyn Progress,
    case_started: &dyn Fn(usize, usize, &str),
) -> Result<Report, JobError> {
    let cases = cases();
    let ceiling = crate::bench::alu_ceiling(ctx)?;
    let mut results = Vec::new();
    // The exact render of the previous case's rays: a fast case's reference.
    let mut exact_rgb: Option<Vec<[f64; 3]>> = None;
    for (i, case) in cases.iter().enumerate() {
        case_started(i, cases.len(), &case.name);
        let model = model_of(case)?;
        let cams = cameras_of(case);
        let rays = timed_rays(&cams, case.rays);
        let tuning = RenderTuning::default();
        let mut base = tuning.options(false, &model);
        base.all_levels = false;
        let (opts, knobs) = if case.mode == "fast" {
            let mut r = renderer(ctx, &model, &base, progress)?;
            let p = super::probe::probe_job(
                &mut r,
                &cams,
                1e-4,
                &base,
                case.budget.unwrap_or(crate::nerf::fast::DEFAULT_MIN_PSNR),
                None,
                progress,
            )?;
            (p.chosen.apply(&base), p.chosen.flags())
        } else {
            (base.clone(), "exact".to_string())
        };
        let mut r = renderer(ctx, &model, &opts, progress)?;
        let (t, mut out) = crate::bench::forward_kept(&mut r, &model, &rays, &opts, repeats)?;
        let rgb = out
            .levels
            .pop()
            .ok_or(crate::nerf::RenderError::NoLevel)?
            .rgb;
        let psnr_to_exact = match (&case.mode[..], &exact_rgb) {
            ("fast", Some(e)) => {
                Some(crate::metrics::psnr_for_report(crate::metrics::psnr(&rgb, e, None)?).0)
            }
            _ => None,
        };
        if case.mode == "exact" {
            exact_rgb = Some(rgb);
        }
        let exact = case.mode == "exact";
        results.push(CaseResult {
            name: case.name.clone(),
            knobs,
            mlp: MlpPath::of(&r),
            seconds: t.seconds,
            rays_per_second: t.rays_per_s,
            mlp_gflops: exact.then_some(t.mlp_gflops),
            share_of_peak: exact.then_some(t.mlp_gflops / ceiling.gflops),
            seconds_per_frame: (FRAME.0 * FRAME.1) as f64 / t.rays_per_s,
            psnr_to_exact,
        });
    }
    let info = ctx.info();
    Ok(Report {
        suite: SUITE.into(),
        suite_version: SUITE_VERSION,
        frame: FRAME,
        repeats,
        cases,
        machine: Machine {
            device: info.name.clone(),
            kind: info.kind.clone(),
            driver: info.driver.clone(),
            api_version: info.api_version.clone(),
            alu_peak_gflops: ceiling.gflops,
        },
        nerfpp: Build {
            version: env!("CARGO_PKG_VERSION").into(),
            commit: option_env!("NERFPP_COMMIT").unwrap_or("unknown").into(),
        },
        results,
    })
}

/// Reads a report (a regular file, bounded), naming the file in its error.
pub fn read(path: &Path) -> Result<Report, JobError> {
    let input = |why: String| JobError::Input {
        path: path.into(),
        why,
    };
    let text =
        crate::io::bounded::read_text(path).map_err(|e| input(format!("cannot read: {e}")))?;
    serde_json::from_str(&text).map_err(|e| input(format!("not a benchmark suite report: {e}")))
}

/// Checks that `reports` (with their files) are of one suite: the same suite and version, the
/// same frame, the same cases; the error names the first difference and both files.
pub fn check_same_suite(reports: &[(&Path, &Report)]) -> Result<(), JobError> {
    let Some(((a_path, a), rest)) = reports.split_first() else {
        return Ok(());
    };
    for (b_path, b) in rest {
        let differ = |what: String| JobError::Input {
            path: b_path.to_path_buf(),
            why: format!(
                "{what}; a report compares only with one of the same suite ({})",
                a_path.display()
            ),
        };
        if (b.suite.as_str(), b.suite_version) != (a.suite.as_str(), a.suite_version) {
            return Err(differ(format!(
                "is of suite {} version {}, {} of {} version {}",
                b.suite,
                b.suite_version,
                a_path.display(),
                a.suite,
                a.suite_version
            )));
        }
        if b.frame != a.frame {
            return Err(differ(format!(
                "its frame is {:?}, that of {} {:?}",
                b.frame,
                a_path.display(),
                a.frame
            )));
        }
        for (ca, cb) in a.cases.iter().zip(&b.cases) {
            if let Some(d) = difference(cb, ca) {
                return Err(differ(format!(
                    "its case `{}` has {d} where {} has `{}` {}",
                    cb.name,
                    a_path.display(),
                    ca.name,
                    difference(ca, cb).unwrap_or_default()
                )));
            }
        }
        if a.cases.len() != b.cases.len() {
            return Err(differ(format!(
                "it has {} cases, {} has {}",
                b.cases.len(),
                a_path.display(),
                a.cases.len()
            )));
        }
    }
    for (p, r) in reports {
        let names: Vec<&str> = r.results.iter().map(|c| c.name.as_str()).collect();
        let cases: Vec<&str> = r.cases.iter().map(|c| c.name.as_str()).collect();
        if names != cases {
            return Err(JobError::Input {
                path: p.to_path_buf(),
                why: format!(
                    "its results ({}) are not its cases ({})",
                    names.join(", "),
                    cases.join(", ")
                ),
            });
        }
    }
    Ok(())
}

/// The fields in which case `a` differs from `b`, with `a`'s values (`rays 256`), or None.
fn difference(a: &Case, b: &Case) -> Option<String> {
    let (va, vb) = (
        serde_json::to_value(a).expect("a case is JSON"),
        serde_json::to_value(b).expect("a case is JSON"),
    );
    let (Some(ma), Some(mb)) = (va.as_object(), vb.as_object()) else {
        return None;
    };
    let d: Vec<String> = ma
        .iter()
        .filter(|(k, v)| mb.get(*k) != Some(*v))
        .map(|(k, v)| format!("{k} {v}"))
        .collect();
    (!d.is_empty()).then(|| d.join(", "))
}

/// The reports side by side as a markdown table, one row per report and case (in the manner
/// of llama-bench's tables): the machine, its driver, nerfpp, the case, the knobs, rays/s and
/// its ratio to the first report's, GFLOP/s and the share of the ceiling, seconds per frame,
/// PSNR to exact. `labels` name the reports (their files).
pub fn markdown(reports: &[(String, &Report)]) -> String {
    let mut t = String::from(
        "| report | device | driver | nerfpp | case | knobs | rays/s | vs first | GFLOP/s | % of peak | s per 1280x720 | PSNR to exact |\n|---|---|---|---|---|---|--:|--:|--:|--:|--:|--:|\n",
    );
    let first = reports.first().map(|(_, r)| *r);
    let opt = |x: Option<f64>, f: &dyn Fn(f64) -> String| x.map_or_else(|| "-".into(), f);
    for (label, r) in reports {
        for (i, c) in r.results.iter().enumerate() {
            let base = first
                .and_then(|f| f.results.get(i))
                .map(|b| b.rays_per_second);
            t.push_str(&format!(
                "| {label} | {} | {} | {} ({}) | {} | {} | {:.0} | {} | {} | {} | {:.2} | {} |\n",
                r.machine.device,
                r.machine.driver,
                r.nerfpp.version,
                r.nerfpp.commit,
                c.name,
                c.knobs,
                c.rays_per_second,
                opt(base, &|b| format!("{:.2}x", c.rays_per_second / b)),
                opt(c.mlp_gflops, &|g| format!("{g:.1}")),
                opt(c.share_of_peak, &|s| format!("{:.0} %", 100.0 * s)),
                c.seconds_per_frame,
                opt(c.psnr_to_exact, &|p| format!("{p:.2} dB")),
            ));
        }
    }
    t
}

/// The reports' rays/s as grouped bars, one group per case, one colour per report.
pub fn chart(path: &Path, reports: &[(String, &Report)]) -> Result<crate::plot::Drawn, JobError> {
    let cases: Vec<String> = reports
        .first()
        .map(|(_, r)| r.cases.iter().map(|c| c.name.clone()).collect())
        .unwrap_or_default();
    let series: Vec<(String, Vec<f64>)> = reports
        .iter()
        .map(|(label, r)| {
            (
                format!("{label}: {}, {}", r.machine.device, r.machine.driver),
                r.results.iter().map(|c| c.rays_per_second).collect(),
            )
        })
        .collect();
    let title = format!(
        "{SUITE} v{SUITE_VERSION}: rays per second of each case, {} side by side (the last level, as a render returns it)",
        if reports.len() == 2 { "two reports".to_string() } else { format!("{} reports", reports.len()) }
    );
    Ok(crate::plot::bars_png(
        path,
        &crate::plot::Bars {
            title: &title,
            value_label: "rays per second (log scale)",
            cases: &cases,
            series: &series,
        },
    )?)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn report(device: &str, rate: f64) -> Report {
        let cases = cases();
        let results = cases
            .iter()
            .map(|c| CaseResult {
                name: c.name.clone(),
                knobs: "exact".into(),
                mlp: MlpPath {
                    path: "portable fp32".into(),
                    coopmat_shape: None,
                    samples_per_invocation: 8,
                    outputs_per_tile: 16,
                    unroll: 1,
                },
                seconds: 1.0,
                rays_per_second: rate,
                mlp_gflops: Some(10.0),
                share_of_peak: Some(0.25),
                seconds_per_frame: (FRAME.0 * FRAME.1) as f64 / rate,
                psnr_to_exact: (c.mode == "fast").then_some(50.0),
            })
            .collect();
        Report {
            suite: SUITE.into(),
            suite_version: SUITE_VERSION,
            frame: FRAME,
            repeats: 3,
            cases,
            machine: Machine {
                device: device.into(),
                kind: "cpu".into(),
                driver: "Mesa".into(),
                api_version: "1.3".into(),
                alu_peak_gflops: 40.0,
            },
            nerfpp: Build {
                version: "0.1.0".into(),
                commit: "abc".into(),
            },
            results,
        }
    }

    #[test]
    fn reports_of_one_suite_compare_and_others_are_refused_naming_the_difference() {
        let (a, b) = (report("A", 100.0), report("B", 250.0));
        let (pa, pb) = (Path::new("a.json"), Path::new("b.json"));
        check_same_suite(&[(pa, &a), (pb, &b)]).expect("one suite");
        let table = markdown(&[("a".into(), &a), ("b".into(), &b)]);
        assert_eq!(table.lines().count(), 2 + 2 * a.cases.len(), "{table}");
        assert!(
            table.contains("| b | B | Mesa | 0.1.0 (abc) | tiny exact | exact | 250 | 2.50x |"),
            "{table}"
        );
        assert!(table.contains("50.00 dB"), "{table}");

        let mut other = b.clone();
        other.cases[2].rays = 1024;
        let e = check_same_suite(&[(pa, &a), (pb, &other)])
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("b.json: its case `paper exact` has rays 1024 where a.json has `paper exact` rays 256"),
            "{e}"
        );
        let mut other = b.clone();
        other.suite_version = 2;
        let e = check_same_suite(&[(pa, &a), (pb, &other)])
            .unwrap_err()
            .to_string();
        assert!(e.contains("version 2") && e.contains("version 1"), "{e}");
        let mut other = b.clone();
        other.cases.pop();
        other.results.pop();
        let e = check_same_suite(&[(pa, &a), (pb, &other)])
            .unwrap_err()
            .to_string();
        assert!(e.contains("it has 3 cases, a.json has 4"), "{e}");
        let mut other = b;
        other.results.swap(0, 1);
        let e = check_same_suite(&[(pa, &a), (pb, &other)])
            .unwrap_err()
            .to_string();
        assert!(e.contains("its results (tiny fast, tiny exact"), "{e}");
    }
}
