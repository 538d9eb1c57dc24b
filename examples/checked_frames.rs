//! A checked render's frames measured in float: each frame of a `render --fast` folder
//! rendered again exactly and with the knob set its render.json says it kept, both in float,
//! and their PSNR next to the estimate and bound the job recorded (the frames' PNGs are 8-bit,
//! which sets a floor near 52 dB on any comparison of them).
//!
//! Each frame's exact render, kept render and check (the exact render of as many pixels as
//! its check took) are timed here, one after the other on the same frame, so their ratio is
//! taken in the same minute (this platform's speed drifts): the job's speed-up without its
//! probe.
//!
//! `cargo run --example checked_frames -- MODEL DATA SPLIT FAST_DIR`

mod common;

use nerfpp::nerf::fast::Knobs;

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let [_, model, data, split, dir] = &a[..] else {
        eprintln!("usage: checked_frames MODEL DATA SPLIT FAST_DIR");
        std::process::exit(2);
    };
    let (model, ds) = common::model_and_data(model, data);
    let job: serde_json::Value = serde_json::from_slice(
        &std::fs::read(std::path::Path::new(dir).join("render.json")).expect("render.json"),
    )
    .expect("render.json parses");
    let ctx = nerfpp::gpu::Context::new(&Default::default()).expect("device");
    let base = common::exact_options(&model);
    let mut r = nerfpp::nerf::Renderer::new(&ctx, &model, &base).expect("renderer");
    println!(
        "frame   measured  estimate  bound  error of the estimate  s exact  s kept + check  knobs"
    );
    let (mut worst, mut off) = (f64::INFINITY, 0.0f64);
    let (mut t_exact, mut t_fast) = (0.0f64, 0.0f64);

    for f in job["frames"].as_array().expect("frames") {
        let name = f["name"].as_str().expect("name");
        let flags = f["flags"].as_str().expect("flags");
        let view = ds.splits[split]
            .iter()
            .find(|v| v.name == name)
            .expect("frame in the split");
        let k = Knobs::from_flags(flags).expect("knob flags");
        let rays = view.camera().rays(1e-4);
        let (exact, s_exact) = timed(&mut r, &rays, &base);
        let t = std::time::Instant::now();
        let (mut out, _) = k
            .render(&mut r, &view.camera(), 1e-4, &base, &|_, _| {})
            .expect("the kept set's render");
        let kept = out.levels.pop().expect("a level").rgb;
        let s_kept = t.elapsed().as_secs_f64();
        let checked = f["estimate"]["rays"].as_u64().unwrap_or(0) as usize;
        let s_check = if checked > 0 {
            let at = nerfpp::nerf::check::stratified_pixels(
                view.camera().width,
                view.camera().height,
                checked,
                0,
            );
            let sub = nerfpp::nerf::check::rays_at(&view.camera(), at.iter().map(|p| p.0), 1e-4);
            timed(&mut r, &sub, &base).1
        } else {
            0.0
        };
        t_exact += s_exact;
        t_fast += s_kept + s_check;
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
            "{name:<7} {measured:8.2} {est:9.2} {bound:6.2} {:+22.2} {s_exact:8.2} {:14.2}  {flags}",
            est - measured,
            s_kept + s_check
        );
    }
    println!("worst frame {worst:.2} dB (float); largest |estimate − measured| {off:.2} dB");
    println!(
        "exact {t_exact:.2} s, kept sets with their checks {t_fast:.2} s: {:.2}x (renders timed in turn on each frame; the probe not included)",
        t_exact / t_fast.max(1e-9)
    );
}

/// `rays` rendered with `o`: the last level's colours and the seconds.
fn timed(
    r: &mut nerfpp::nerf::Renderer,
    rays: &nerfpp::rays::Rays,
    o: &nerfpp::nerf::RenderOptions,
) -> (Vec<[f64; 3]>, f64) {
    let t = std::time::Instant::now();
    let rgb = r
        .render(rays, o)
        .expect("render")
        .levels
        .pop()
        .expect("a level")
        .rgb;
    (rgb, t.elapsed().as_secs_f64())
}
