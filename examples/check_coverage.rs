//! How often a frame check's bound covers the truth and its estimate lands within 1 dB, over
//! many draws, on every view of a split: each view is rendered once exactly and once with a
//! knob set, and the check's draws are then simulated from the two full renders (a check's
//! exact rays are the exact render's pixels bit for bit: `tests/render_job.rs` checks that the
//! simulated check is the job's own), so hundreds of checks cost no rendering. Prints one line
//! per view and design, and the totals.
//!
//! `cargo run --example check_coverage -- MODEL DATA SPLIT "FLAGS" [TRIALS] [SPEEDUP]`, FLAGS as
//! `render --fast` prints them, TRIALS draws per view (default 400), SPEEDUP the frame's
//! speed-up that sizes the check (default 1.7, the probe's usual one on the built-in scene).
//! An interpolated set (`--pixel-interp TOL` in FLAGS) is its twin's frame, the check sized to
//! the rays it traced. Environment: `FIXED=N` checks N pixels in one draw instead of the job's
//! sizing; `PROXIES=1` prints, per view, the share of the error on filled pixels and the
//! relative standard error an unstratified draw of 360 pixels would have with each of several
//! densities, the error itself (an oracle no check has) among them; `DIAG=1` the worst pixels.

mod common;

use nerfpp::nerf::check::{self, CheckDesign};
use nerfpp::nerf::fast::Knobs;
use nerfpp::nerf::pixel_interp::interpolate;

fn main() {
    let a: Vec<String> = std::env::args().collect();
    if a.len() < 5 {
        eprintln!("usage: check_coverage MODEL DATA SPLIT FLAGS [TRIALS] [SPEEDUP]");
        std::process::exit(2);
    }
    let (model, data, split, flags) = (&a[1], &a[2], &a[3], &a[4]);
    let trials: u64 = a.get(5).map_or(400, |s| s.parse().expect("TRIALS"));
    let speedup: f64 = a.get(6).map_or(1.7, |s| s.parse().expect("SPEEDUP"));
    let (model, ds) = common::model_and_data(model, data);
    let k = Knobs::from_flags(flags).expect("FLAGS as render --fast prints them");
    let ctx = nerfpp::gpu::Context::new(&Default::default()).expect("device");
    let base = common::exact_options(&model);
    let mut r = nerfpp::nerf::Renderer::new(&ctx, &model, &base).expect("renderer");
    let designs: Vec<(String, (CheckDesign, f64))> = std::env::var("DESIGNS")
        .ok()
        .map(|s| {
            s.split(';')
                .filter(|d| !d.is_empty())
                .map(|d| (d.to_string(), parse(d)))
                .collect()
        })
        .unwrap_or_else(|| vec![("default".into(), (CheckDesign::default(), check::BOUND_Z))]);
    let budget = nerfpp::nerf::fast::DEFAULT_MIN_PSNR;
    let mut totals = vec![(0usize, 0usize, 0usize, 0.0f64); designs.len()];
    let fixed: Option<usize> = std::env::var("FIXED")
        .ok()
        .map(|v| v.parse().expect("FIXED"));
    let limit: usize = std::env::var("LIMIT").map_or(usize::MAX, |v| v.parse().expect("LIMIT"));
    let views = &ds.splits[split][..ds.splits[split].len().min(limit)];
    for view in views {
        let cam = view.camera();
        let rays = cam.rays(1e-4);
        let exact = r.render(&rays, &base).expect("exact").levels.remove(0);
        let fast = r
            .render(&rays, &k.apply(&base))
            .expect("fast")
            .levels
            .remove(0);
        // An interpolated set: its twin (the two-pass render bit for bit), and the check
        // sized to the rays it traced, as a job sizes it.
        let set = fast.clone();
        let (fast, speedup) = if k.pixel_interp > 0.0 {
            let (l, traced) = interpolate(&fast, cam.width, cam.height, k.pixel_interp);
            let px = (cam.width * cam.height) as f64;
            (l, speedup * px / traced.max(1) as f64)
        } else {
            (fast, speedup)
        };
        let truth = nerfpp::metrics::psnr(&fast.rgb, &exact.rgb, None).expect("psnr");
        let pixels = cam.width * cam.height;
        if std::env::var("DIAG").is_ok() {
            diagnose((cam.width, cam.height), &fast, &set, &exact);
        }
        if std::env::var("PROXIES").is_ok() {
            proxies((cam.width, cam.height), &fast, &exact, k.pixel_interp, 360);
        }
        for (t, (name, (design, z))) in totals.iter_mut().zip(&designs) {
            let (mut covered, mut within, mut rays_sum, mut false_accept) = (0, 0, 0, 0);
            let mut gap = 0.0;
            for index in 0..trials {
                let est = match fixed {
                    // A check of a fixed size (no second draw): what a given size buys.
                    Some(n) => design
                        .run::<std::convert::Infallible>(
                            (cam.width, cam.height),
                            &fast,
                            Some(n),
                            speedup,
                            check::check_seed(index, 0),
                            *z,
                            |px| Ok(px.iter().map(|&p| exact.rgb[p]).collect()),
                        )
                        .unwrap_or_else(|never| match never {}),
                    None => design.simulate(
                        (cam.width, cam.height),
                        &fast,
                        &exact.rgb,
                        speedup,
                        *z,
                        index,
                    ),
                };
                covered += usize::from(est.psnr_lower <= truth);
                within += usize::from((est.psnr - truth).abs() <= 1.0);
                rays_sum += est.rays;
                gap += (est.psnr - est.psnr_lower) / trials as f64;
                false_accept += usize::from(truth < budget && est.psnr_lower >= budget);
            }
            let share = rays_sum as f64 / trials as f64 / pixels as f64;
            println!(
                "{} {name}: truth {truth:.2} dB; bound covers {:.1} %, within 1 dB {:.1} %, {:.0} rays ({:.1} % of the pixels), bound {gap:.2} dB under the estimate{}",
                view.name,
                100.0 * covered as f64 / trials as f64,
                100.0 * within as f64 / trials as f64,
                rays_sum as f64 / trials as f64,
                100.0 * share,
                if truth < budget {
                    format!(", accepted at {budget} dB in {false_accept} of {trials}")
                } else {
                    String::new()
                }
            );
            t.0 += covered;
            t.1 += within;
            t.2 += trials as usize;
            t.3 += share;
        }
    }
    let views = views.len().max(1) as f64;
    for ((name, _), t) in designs.iter().zip(&totals) {
        println!(
            "all {name}: bound covers {:.1} %, within 1 dB {:.1} %, {:.1} % of the pixels",
            100.0 * t.0 as f64 / t.2 as f64,
            100.0 * t.1 as f64 / t.2 as f64,
            100.0 * t.3 / views
        );
    }
}

/// A design as `share=S,z=Z` (either part may be left out: the default's).
fn parse(s: &str) -> (CheckDesign, f64) {
    let mut d = CheckDesign::default();
    let mut z = check::BOUND_Z;
    for kv in s.split(',') {
        match kv.split_once('=') {
            Some(("share", v)) => d.proxy_share = v.parse().expect("share"),
            Some(("z", v)) => z = v.parse().expect("z"),
            _ if kv == "default" => {}
            _ => panic!("DESIGNS: {kv}: share=S or z=Z"),
        }
    }
    (d, z)
}

/// Each pixel's squared error to the exact render, the mean over its channels (what a check's
/// d_j is).
fn squared_errors(
    fast: &nerfpp::output::LevelOutput,
    exact: &nerfpp::output::LevelOutput,
) -> Vec<f64> {
    fast.rgb
        .iter()
        .zip(&exact.rgb)
        .map(|(a, b)| (0..3).map(|c| (a[c] - b[c]).powi(2)).sum::<f64>() / 3.0)
        .collect()
}

/// Where a frame's worst pixels sit against the check's proxy: each one's share of the
/// squared error (and without interpolation: `set`, the knob set's own render), its proxy's rank
/// (0 = the most marked pixel), its opacity and position.
fn diagnose(
    (w, h): (usize, usize),
    fast: &nerfpp::output::LevelOutput,
    set: &nerfpp::output::LevelOutput,
    exact: &nerfpp::output::LevelOutput,
) {
    let proxy = nerfpp::nerf::check::edge_proxy(&fast.rgb, &fast.fg_weights_sum, w, h);
    let d = squared_errors(fast, exact);
    let d_set = squared_errors(set, exact);
    let total: f64 = d.iter().sum();
    let mut by_p: Vec<usize> = (0..w * h).collect();
    by_p.sort_by(|&a, &b| proxy[b].total_cmp(&proxy[a]));
    let mut rank = vec![0; w * h];
    for (r, &i) in by_p.iter().enumerate() {
        rank[i] = r;
    }
    let mut by_d: Vec<usize> = (0..w * h).collect();
    by_d.sort_by(|&a, &b| d[b].total_cmp(&d[a]));
    for &i in &by_d[..12] {
        println!(
            "  pixel ({}, {}): {:.1} % of the error ({:.1} % without interpolation), proxy rank {} ({:.3}), opacity fast {:.3} exact {:.3}, bg_lambda {:.3}",
            i % w,
            i / w,
            100.0 * d[i] / total,
            100.0 * d_set[i] / total,
            rank[i],
            proxy[i],
            fast.fg_weights_sum[i],
            exact.fg_weights_sum[i],
            exact.bg_lambda[i]
        );
    }
    let held = |share: f64| {
        by_p[..(share * (w * h) as f64) as usize]
            .iter()
            .map(|&i| d[i])
            .sum::<f64>()
            / total
    };
    println!(
        "  the proxy's top 1 / 5 / 20 % hold {:.0} / {:.0} / {:.0} % of the error",
        100.0 * held(0.01),
        100.0 * held(0.05),
        100.0 * held(0.2)
    );
}

/// The relative standard error of a check of `n` pixels drawn with density ∝ (1 − s)/N +
/// s·p/Σp (no strata: an upper bound on the stratified draw's), for squared errors `d`.
fn rel_se(d: &[f64], p: &[f64], s: f64, n: usize) -> f64 {
    let nn = d.len() as f64;
    let ps: f64 = p.iter().sum();
    let m = d.iter().sum::<f64>() / nn;
    let mut e2 = 0.0;
    for (di, pi) in d.iter().zip(p) {
        let q = (1.0 - s) / nn + if ps > 0.0 { s * pi / ps } else { s / nn };
        e2 += di * di / (nn * nn * q);
    }
    ((e2 - m * m).max(0.0) / n as f64).sqrt() / m
}

fn proxies(
    (w, h): (usize, usize),
    fast: &nerfpp::output::LevelOutput,
    exact: &nerfpp::output::LevelOutput,
    tol: f32,
    n: usize,
) {
    use nerfpp::nerf::pixel_interp::{decide, Fill};
    let d = squared_errors(fast, exact);
    let total: f64 = d.iter().sum();
    let fills = decide(w, h, tol as f64, |p| (fast.rgb[p], fast.fg_weights_sum[p]));
    let filled: f64 = fills
        .iter()
        .zip(&d)
        .filter(|(f, _)| matches!(f, Fill::Mean(_)))
        .map(|(_, d)| d)
        .sum();
    let edge = nerfpp::nerf::check::edge_proxy(&fast.rgb, &fast.fg_weights_sum, w, h);
    let span: Vec<f64> = fills
        .iter()
        .enumerate()
        .map(|(p, f)| match f {
            Fill::Mean(c) => {
                let mut s = 0.0f64;
                for k in 0..4 {
                    let v = |q: usize| {
                        if k < 3 {
                            fast.rgb[q][k]
                        } else {
                            fast.fg_weights_sum[q]
                        }
                    };
                    let lo = c.iter().map(|&q| v(q)).fold(f64::INFINITY, f64::min);
                    let hi = c.iter().map(|&q| v(q)).fold(f64::NEG_INFINITY, f64::max);
                    s = s.max(hi - lo);
                }
                s
            }
            _ => edge[p],
        })
        .collect();
    let sq = |v: &[f64]| v.iter().map(|x| x * x).collect::<Vec<_>>();
    let sqrt_d: Vec<f64> = d.iter().map(|x| x.sqrt()).collect();
    let uni = vec![1.0; w * h];
    print!(
        "  filled pixels hold {:.0} % of the error; rel se at {n}:",
        100.0 * filled / total
    );
    for (name, p) in [
        ("uniform", &uni),
        ("edge", &edge),
        ("edge²", &sq(&edge)),
        ("span", &span),
        ("span²", &sq(&span)),
        ("√d", &sqrt_d),
        ("d", &d),
    ] {
        print!(
            " {name} {:.2}/{:.2}",
            rel_se(&d, p, 0.5, n),
            rel_se(&d, p, 0.8, n)
        );
    }
    println!();
}
