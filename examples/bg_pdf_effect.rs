//! Measures what correcting the official background importance-sampling quirk (mirrored pdf)
//! does on its own: same model, same numeric mode, same sample budget; PSNR of the fine level
//! against the dataset's images (or, without a dataset, the timing camera) and against a dense
//! reference (the correct pdf with 4x the samples).
//! `cargo run --example bg_pdf_effect -- MODEL.safetensors [DATA_DIR [SPLIT]]`

use nerfpp::gpu::{Context, ContextDesc};
use nerfpp::model::Model;
use nerfpp::nerf::{BgPdf, RenderOptions, Renderer};
use nerfpp::rays::Rays;

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let path = args
        .get(1)
        .map(String::as_str)
        .unwrap_or("tests/fixtures/nerfnet_tiny.safetensors");
    let base = Model::load(path.as_ref())?;
    let ctx = Context::new(&ContextDesc::from_env()?)?;
    // Views: (rays, image or None).
    let mut views: Vec<(Rays, Option<Vec<[f64; 3]>>)> = Vec::new();
    if let Some(dir) = args.get(2) {
        let split = args.get(3).map(String::as_str).unwrap_or("test");
        let ds = nerfpp::scene::formats::read(
            dir.as_ref(),
            nerfpp::scene::formats::Format::Auto,
            &Default::default(),
        )?;
        let images = nerfpp::train::load_images(&ds.splits[split], [1.0; 3])?;
        for img in images {
            let gt = img.rgb.iter().map(|p| p.map(f64::from)).collect();
            views.push((img.view.camera().rays(1e-4), Some(gt)));
        }
    } else {
        views.push((nerfpp::bench::timing_camera(48, 48).rays(1e-4), None));
    }
    let numeric = base.numeric_mode();
    let with_samples = |f: usize| {
        let mut m = base.clone();
        m.config.cascade_samples = base.config.cascade_samples.iter().map(|n| n * f).collect();
        m
    };
    let render = |m: &Model, pdf: BgPdf, rays: &Rays| -> anyhow::Result<Vec<[f64; 3]>> {
        let opts = RenderOptions {
            numeric,
            bg_pdf: Some(pdf),
            ..Default::default()
        };
        let mut r = Renderer::new(&ctx, m, &opts)?;
        Ok(r.render(rays, &opts)?.levels.pop().expect("fine level").rgb)
    };
    println!(
        "model {path} ({} numerics, samples {:?}), {} views; reference: correct pdf, 4x samples",
        numeric.name(),
        base.config.cascade_samples,
        views.len()
    );
    let dense = with_samples(4);
    let mut sums = [[0.0f64; 2]; 2];
    for (rays, gt) in &views {
        let reference = render(&dense, BgPdf::Correct, rays)?;
        for (k, pdf) in [BgPdf::Mirrored, BgPdf::Correct].into_iter().enumerate() {
            let rgb = render(&base, pdf, rays)?;
            sums[k][0] += nerfpp::metrics::psnr(&rgb, &reference, None).expect("same sizes");
            if let Some(gt) = gt {
                sums[k][1] += nerfpp::metrics::psnr(&rgb, gt, None).expect("same sizes");
            }
        }
    }
    let n = views.len() as f64;
    for (k, name) in ["mirrored (official quirk)", "correct                 "]
        .iter()
        .enumerate()
    {
        print!(
            "bg pdf {name}: PSNR to the dense reference {:6.2} dB",
            sums[k][0] / n
        );
        if views[0].1.is_some() {
            print!(", to the images {:6.2} dB", sums[k][1] / n);
        }
        println!();
    }
    Ok(())
}
