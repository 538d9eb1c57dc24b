//! A checked render's frames measured in float: each frame of a `render --fast` folder
//! rendered again exactly and with the knob set its render.json says it kept, both in float,
//! and their PSNR next to the estimate and bound the job recorded (the frames' PNGs are 8-bit,
//! which sets a floor near 52 dB on any comparison of them).
//!
//! `cargo run --example checked_frames -- MODEL DATA SPLIT FAST_DIR`

use nerfpp::nerf::fast::Knobs;

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let [_, model, data, split, dir] = &a[..] else {
        eprintln!("usage: checked_frames MODEL DATA SPLIT FAST_DIR");
        std::process::exit(2);
    };
    let model = nerfpp::model::Model::load(std::path::Path::new(model)).expect("model");
    let ds = nerfpp::scene::formats::read(
        std::path::Path::new(data),
        nerfpp::scene::formats::Format::Auto,
        &Default::default(),
    )
    .expect("data");
    let job: serde_json::Value = serde_json::from_slice(
        &std::fs::read(std::path::Path::new(dir).join("render.json")).expect("render.json"),
    )
    .expect("render.json parses");
    let ctx = nerfpp::gpu::Context::new(&Default::default()).expect("device");
    let base = nerfpp::nerf::RenderOptions {
        numeric: model.numeric_mode(),
        all_levels: false,
        ..Default::default()
    };
    let mut r = nerfpp::nerf::Renderer::new(&ctx, &model, &base).expect("renderer");
    println!("frame   measured  estimate  bound  error of the estimate  knobs");
    let (mut worst, mut off) = (f64::INFINITY, 0.0f64);
    for f in job["frames"].as_array().expect("frames") {
        let name = f["name"].as_str().expect("name");
        let flags = f["flags"].as_str().expect("flags");
        let view = ds.splits[split]
            .iter()
            .find(|v| v.name == name)
            .expect("frame in the split");
        let k = Knobs::from_flags(flags).expect("knob flags");
        let rays = view.camera().rays(1e-4);
        let exact = r
            .render(&rays, &base)
            .expect("exact")
            .levels
            .pop()
            .expect("a level")
            .rgb;
        let kept = r
            .render(&rays, &k.apply(&base))
            .expect("kept set")
            .levels
            .pop()
            .expect("a level")
            .rgb;
        // The same render as the job's: its 8-bit frame, pixel for pixel.
        let png = image::open(std::path::Path::new(dir).join(format!("{name}.png")))
            .expect("the job's frame")
            .to_rgb8();
        let differ = png
            .pixels()
            .zip(&kept)
            .filter(|(q, c)| (0..3).any(|i| q[i] != (c[i].clamp(0.0, 1.0) * 255.0).round() as u8))
            .count();
        assert!(
            differ * 1000 <= kept.len(),
            "{name}: {differ} pixels differ from the job's frame: not the render it kept"
        );
        let measured = nerfpp::metrics::psnr(&kept, &exact, None).expect("psnr");
        let (est, bound) = (
            f["estimate"]["psnr"].as_f64().unwrap_or(f64::NAN),
            f["estimate"]["psnr_lower"].as_f64().unwrap_or(f64::NAN),
        );
        worst = worst.min(measured);
        if est.is_finite() {
            off = off.max((est - measured).abs());
        }
        println!(
            "{name:<7} {measured:8.2} {est:9.2} {bound:6.2} {:+22.2}  {flags}",
            est - measured
        );
    }
    println!("worst frame {worst:.2} dB (float); largest |estimate − measured| {off:.2} dB");
}
