//! How a frame's error to the exact render is spread, and what a checked render's estimate of
//! it sees: float and 8-bit PSNR of one knob set on one camera, and the estimate from checks
//! of several sizes, drawn as a job draws them (leaning on the approximate render's edges) and
//! uniformly.
//!
//! `cargo run --example check_error -- MODEL DATA SPLIT FRAME "FLAGS"` where FLAGS are the
//! knob set's as `render --fast` prints them (e.g. `--early-stop 0.01 --segment 8
//! --adaptive-samples 32`).

mod common;

use nerfpp::nerf::check;
use nerfpp::nerf::fast::Knobs;

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let [_, model, data, split, frame, flags] = &a[..] else {
        eprintln!("usage: check_error MODEL DATA SPLIT FRAME FLAGS");
        std::process::exit(2);
    };
    let (model, ds) = common::model_and_data(model, data);
    let view = ds.splits[split]
        .iter()
        .find(|v| &v.name == frame)
        .expect("frame");
    let k = Knobs::from_flags(flags).expect("FLAGS as render --fast prints them");
    let ctx = nerfpp::gpu::Context::new(&Default::default()).expect("device");
    let base = common::exact_options(&model);
    let mut r = nerfpp::nerf::Renderer::new(&ctx, &model, &base).expect("renderer");
    let cam = view.camera();
    let rays = cam.rays(1e-4);
    let exact = r.render(&rays, &base).expect("exact").levels.remove(0).rgb;
    let fast = r
        .render(&rays, &k.apply(&base))
        .expect("fast")
        .levels
        .remove(0)
        .rgb;
    let q = |v: &[[f64; 3]]| {
        v.iter()
            .map(|p| p.map(|c| ((c.clamp(0.0, 1.0) * 255.0 + 0.5) as u8) as f64 / 255.0))
            .collect::<Vec<_>>()
    };
    let psnr = nerfpp::metrics::psnr(&fast, &exact, None).expect("psnr");
    let psnr8 = nerfpp::metrics::psnr(&q(&fast), &q(&exact), None).expect("psnr");
    let mut d: Vec<f64> = fast
        .iter()
        .zip(&exact)
        .map(|(a, b)| (0..3).map(|c| (a[c] - b[c]).powi(2)).sum::<f64>() / 3.0)
        .collect();
    let total: f64 = d.iter().sum();
    d.sort_by(|a, b| b.total_cmp(a));
    let top = |share: f64| {
        d[..((d.len() as f64 * share) as usize).max(1)]
            .iter()
            .sum::<f64>()
            / total
    };
    println!("{}: {} — float PSNR {psnr:.2} dB, 8-bit {psnr8:.2} dB; the worst 1 % of pixels hold {:.0} % of the squared error, the worst 0.1 % {:.0} %", view.name, k.flags(), 100.0 * top(0.01), 100.0 * top(0.001));
    proxies(
        &mut r,
        &rays,
        &k.apply(&base),
        (cam.width, cam.height),
        &fast,
        &exact,
        total,
    );
    // The check as a job draws it (from the approximate render's edges), and a uniform draw
    // of the same size, 20 draws each.
    let level = r
        .render(&rays, &k.apply(&base))
        .expect("fast")
        .levels
        .remove(0);
    let edges = check::edge_proxy(&level.rgb, &level.fg_weights_sum, cam.width, cam.height);
    // The job's own check (its size for this frame at the probe's usual speed-up of 1.7, and
    // its second draw where the first is imprecise), 20 frames' keys.
    let plan = nerfpp::nerf::job::Plan {
        chain: vec![
            nerfpp::nerf::job::Rung::new(k, 1.7),
            nerfpp::nerf::job::Rung::exact(),
        ],
        min_psnr: nerfpp::nerf::fast::DEFAULT_MIN_PSNR,
        z: check::Z_95,
        check_rays: None,
    };
    let out = r.render(&rays, &k.apply(&base)).expect("fast");
    let est: Vec<check::Estimate> = (0..20)
        .map(|index| {
            let f = nerfpp::nerf::job::Frame {
                camera: &cam,
                min_depth: 1e-4,
                index,
                name: "",
            };
            nerfpp::nerf::job::check(&mut r, &f, &base, &plan, &out, cam.width * cam.height, 0)
                .expect("check")
        })
        .collect();
    let rays_used = est.iter().map(|e| e.rays).sum::<usize>() / est.len();
    summarise(
        &format!("job's check ({rays_used} rays on average)"),
        &est,
        psnr,
    );
    for n in [256, 1024, 4096] {
        for (name, proxy) in [("edges", &edges[..]), ("uniform", &[][..])] {
            let est: Vec<check::Estimate> = (0..20)
                .map(|seed| {
                    let at = check::proxy_draws(cam.width, cam.height, n, proxy, seed);
                    let ea: Vec<_> = at.draws.iter().map(|d| fast[d.pixel]).collect();
                    let ee: Vec<_> = at.draws.iter().map(|d| exact[d.pixel]).collect();
                    check::estimate(&ea, &ee, &at, rays.len(), check::Z_95)
                })
                .collect();
            summarise(&format!("{n:>5} check rays ({name:>7})"), &est, psnr);
        }
    }
}

/// One line on 20 estimates of a frame whose PSNR to exact is `psnr`.
fn summarise(what: &str, est: &[check::Estimate], psnr: f64) {
    let above = est.iter().filter(|e| e.psnr_lower > psnr).count();
    let within = est.iter().filter(|e| (e.psnr - psnr).abs() <= 1.0).count();
    let mean = est.iter().map(|e| e.psnr).sum::<f64>() / est.len() as f64;
    let (lo, hi) = est
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), e| {
            (a.min(e.psnr), b.max(e.psnr))
        });
    println!("  {what}, 20 draws: estimate {mean:.2} dB (range {lo:.2}..{hi:.2}), within 1 dB in {within}/20; bound above the truth in {above}/20");
}

/// Proxies of where the error is, from the approximate render alone: the image's local
/// contrast, and the coarse level's disagreement with the fine one; how much of the squared
/// error (`total` in all) their top pixels hold.
fn proxies(
    r: &mut nerfpp::nerf::Renderer,
    rays: &nerfpp::rays::Rays,
    opts: &nerfpp::nerf::RenderOptions,
    (w, h): (usize, usize),
    fast: &[[f64; 3]],
    exact: &[[f64; 3]],
    total: f64,
) {
    let contrast: Vec<f64> = (0..w * h)
        .map(|i| {
            let (u, v) = (i % w, i / w);
            let mut m = 0.0f64;
            for (du, dv) in [(-1i64, 0i64), (1, 0), (0, -1), (0, 1)] {
                let (x, y) = (u as i64 + du, v as i64 + dv);
                if x >= 0 && y >= 0 && (x as usize) < w && (y as usize) < h {
                    let j = y as usize * w + x as usize;
                    m = m.max(
                        (0..3)
                            .map(|c| (fast[i][c] - fast[j][c]).abs())
                            .fold(0.0, f64::max),
                    );
                }
            }
            m
        })
        .collect();
    let both = r
        .render(
            rays,
            &nerfpp::nerf::RenderOptions {
                all_levels: true,
                ..opts.clone()
            },
        )
        .expect("levels");
    let cascade: Vec<f64> = both.levels[0]
        .rgb
        .iter()
        .zip(&both.levels[1].rgb)
        .map(|(a, b)| (0..3).map(|c| (a[c] - b[c]).abs()).fold(0.0, f64::max))
        .collect();
    let err: Vec<f64> = fast
        .iter()
        .zip(exact)
        .map(|(a, b)| (0..3).map(|c| (a[c] - b[c]).powi(2)).sum::<f64>() / 3.0)
        .collect();
    for (name, proxy) in [("contrast", &contrast), ("coarse-vs-fine", &cascade)] {
        let mut idx: Vec<usize> = (0..w * h).collect();
        idx.sort_by(|&a, &b| proxy[b].total_cmp(&proxy[a]));
        let held = |share: f64| {
            idx[..((idx.len() as f64 * share) as usize).max(1)]
                .iter()
                .map(|&i| err[i])
                .sum::<f64>()
                / total
        };
        println!("  {name}: its top 1 % of pixels hold {:.0} % of the squared error, top 2 % {:.0} %, top 5 % {:.0} %, top 10 % {:.0} %", 100.0 * held(0.01), 100.0 * held(0.02), 100.0 * held(0.05), 100.0 * held(0.10));
    }
}
