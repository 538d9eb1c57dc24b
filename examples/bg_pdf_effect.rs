//! Measures what correcting the official background importance-sampling quirk (mirrored pdf) does:
//! same model, same sample budget, error of the fine level against a dense reference
//! (`cargo run --example bg_pdf_effect -- MODEL.safetensors [N0 N1]`).

use nerfpp::gpu::{Context, ContextDesc};
use nerfpp::model::{Model, NumericMode};
use nerfpp::nerf::{RenderOptions, Renderer};

fn psnr(a: &[[f64; 3]], b: &[[f64; 3]]) -> (f64, f64) {
    let mut se = 0.0;
    let mut max = 0.0f64;
    for (x, y) in a.iter().zip(b) {
        for c in 0..3 {
            se += (x[c] - y[c]).powi(2);
            max = max.max((x[c] - y[c]).abs());
        }
    }
    let mse = se / (3 * a.len()) as f64;
    (-10.0 * mse.log10(), max)
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let path = args
        .get(1)
        .map(String::as_str)
        .unwrap_or("tests/fixtures/nerfnet_tiny.safetensors");
    let base = Model::load(path.as_ref())?;
    let ctx = Context::new(&ContextDesc::from_env())?;
    let rays = nerfpp::bench::timing_camera(48, 48).rays(1e-4);
    let with_samples = |n0: usize, n1: usize| {
        let mut m = base.clone();
        m.config.cascade_samples = vec![n0, n1];
        m
    };
    let render = |m: &Model, numeric: NumericMode| -> anyhow::Result<Vec<[f64; 3]>> {
        let opts = RenderOptions {
            numeric,
            ..Default::default()
        };
        let mut r = Renderer::new(&ctx, m, &opts)?;
        Ok(r.render(&rays, &opts)?
            .levels
            .pop()
            .expect("fine level")
            .bg_rgb)
    };
    let (n0, n1) = (
        base.config.cascade_samples[0],
        base.config.cascade_samples[1],
    );
    let reference = render(&with_samples(256, 256), NumericMode::Robust)?;
    println!(
        "model {path}, {} rays, reference: robust 256+256 samples (fine-level bg_rgb)",
        rays.len()
    );
    for (n0, n1) in [(n0, n1), (n0, 2 * n1)] {
        let m = with_samples(n0, n1);
        for mode in [NumericMode::Official, NumericMode::Robust] {
            let (p, mx) = psnr(&render(&m, mode)?, &reference);
            let pdf = if mode == NumericMode::Official {
                "mirrored pdf (official)"
            } else {
                "correct pdf (robust)  "
            };
            println!("{n0:>3}+{n1:<3} {pdf}: bg_rgb PSNR to reference {p:6.2} dB, max |Δ| {mx:.4}");
        }
    }
    Ok(())
}
