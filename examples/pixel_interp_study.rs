//! Image-space interpolation (`--pixel-interp`) at several tolerances, measured in float: each
//! view of a split rendered exactly and with a knob set, then the set's render interpolated
//! by the twin ([`nerfpp::nerf::pixel_interp::interpolate`], which is the two-pass render bit
//! for bit) at each tolerance; per view, the share of pixels rendered and the PSNR to the
//! exact render.
//!
//! `cargo run --release --example pixel_interp_study -- MODEL DATA SPLIT "FLAGS" [TOL,TOL,...]`
//! (FLAGS as `render --fast` prints them, or `exact`).

mod common;

use nerfpp::nerf::fast::Knobs;
use nerfpp::nerf::pixel_interp::interpolate;

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let (model, data, split, flags, tols) = match &a[..] {
        [_, m, d, s, f] => (m, d, s, f, "0.02,0.04,0.08,0.16".to_string()),
        [_, m, d, s, f, t] => (m, d, s, f, t.clone()),
        _ => {
            eprintln!("usage: pixel_interp_study MODEL DATA SPLIT FLAGS [TOL,TOL,...]");
            std::process::exit(2);
        }
    };
    let tols: Vec<f32> = tols
        .split(',')
        .map(|t| t.parse().expect("a tolerance"))
        .collect();
    let (model, ds) = common::model_and_data(model, data);
    let ctx = nerfpp::gpu::Context::new(&Default::default()).expect("device");
    let base = common::exact_options(&model);
    let mut r = nerfpp::nerf::Renderer::new(&ctx, &model, &base).expect("renderer");
    let k = Knobs::from_flags(flags).expect("FLAGS as render --fast prints them");
    print!("view    set (dB)");
    for t in &tols {
        print!("   tol {t}: dB, rendered");
    }
    println!();
    for view in &ds.splits[split] {
        let cam = view.camera();
        let rays = cam.rays(1e-4);
        let exact = r.render(&rays, &base).expect("exact").levels.remove(0);
        let set = r
            .render(&rays, &k.apply(&base))
            .expect("set")
            .levels
            .remove(0);
        let psnr = |x: &[[f64; 3]]| nerfpp::metrics::psnr(x, &exact.rgb, None).expect("psnr");
        print!("{:<7} {:8.2}", view.name, psnr(&set.rgb));
        for &t in &tols {
            let (l, traced) = interpolate(&set, cam.width, cam.height, t);
            print!(
                "   {:14.2} {:5.1} %",
                psnr(&l.rgb),
                100.0 * traced as f64 / (cam.width * cam.height) as f64
            );
        }
        println!();
    }
}
