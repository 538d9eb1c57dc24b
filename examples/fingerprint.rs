//! Bit fingerprints of what a refactor must leave bit-identical: the exact render, its debug
//! outputs, a render that leaves samples out (grid, early stop, importance counts, spent
//! backgrounds) on three test views, and three chunked training steps (plain, and with early
//! ray termination) with the workspace's bytes. Run it on two commits and compare the lines:
//!
//! `cargo run --example fingerprint -- MODEL[,MODEL…] DATA`
//!
//! where `MODEL+bounded` is MODEL with its background replaced by a constant colour (a bounded
//! scene) and DATA a capture with a test split (e.g. `nerfpp synth --out D --width 96
//! --height 72 --train 48 --test 8`).
use nerfpp::model::{Model, NumericMode};
use nerfpp::nerf::train_step::{AdamConfig, TrainChunk, Trainer};
use nerfpp::nerf::{MlpChoice, RenderOptions};

fn fnv(bits: impl Iterator<Item = u64>) -> u64 {
    let mut h: u64 = 0xcbf29ce484222325;
    for b in bits {
        h ^= b;
        h = h.wrapping_mul(0x100000001b3);
    }
    h
}
fn h_out(o: &nerfpp::output::RenderOutput) -> u64 {
    fnv(o
        .levels
        .iter()
        .flat_map(|l| {
            l.rgb
                .iter()
                .flat_map(|p| p.iter().map(|x| x.to_bits()))
                .chain(l.fg_depth.iter().map(|x| x.to_bits()))
                .chain(
                    l.bg_weights
                        .iter()
                        .flat_map(|r| r.iter().map(|x| x.to_bits())),
                )
                .chain(
                    l.fg_z_vals
                        .iter()
                        .flat_map(|r| r.iter().map(|x| x.to_bits())),
                )
                .collect::<Vec<_>>()
        })
        .chain(o.mlp_evals.iter().flat_map(|m| m.iter().copied())))
}
fn main() {
    let a: Vec<String> = std::env::args().collect();
    if a.len() != 3 {
        eprintln!("usage: fingerprint MODEL[,MODEL...] DATA");
        std::process::exit(2);
    }
    let tmp = std::env::temp_dir().join(format!("nerfpp-fingerprint-{}", std::process::id()));
    std::fs::create_dir_all(&tmp).expect("temp dir");
    let ds = nerfpp::scene::formats::read(
        std::path::Path::new(&a[2]),
        nerfpp::scene::formats::Format::Auto,
        &Default::default(),
    )
    .expect("data");
    let ctx = nerfpp::gpu::Context::new(&Default::default()).expect("device");
    for path in a[1].split(',') {
        let model = match path.strip_suffix("+bounded") {
            Some(p) => {
                let mut m = Model::load(std::path::Path::new(p)).expect("model");
                m.config.background = nerfpp::model::Background::Colour([0.2, 0.3, 0.4]);
                m.save(std::path::Path::new("/tmp/fp/bounded.safetensors"))
                    .expect("save");
                Model::load(std::path::Path::new("/tmp/fp/bounded.safetensors")).expect("load")
            }
            None => Model::load(std::path::Path::new(path)).expect("model"),
        };
        let views = &ds.splits["test"];
        let base = RenderOptions {
            numeric: model.numeric_mode(),
            tile_rays: 1000,
            ..Default::default()
        };
        let mut r = nerfpp::nerf::Renderer::new(&ctx, &model, &base).expect("renderer");
        for (name, opts) in [
            ("exact", base.clone()),
            (
                "debug",
                RenderOptions {
                    debug: true,
                    ..base.clone()
                },
            ),
            (
                "culled",
                RenderOptions {
                    empty_below: 0.01,
                    stop_below: 0.01,
                    segment: 8,
                    adaptive: 32.0,
                    spent_below: 0.01,
                    ..base.clone()
                },
            ),
        ] {
            let mut hs = vec![];
            for v in views.iter().take(3) {
                let rays = v.camera().rays(1e-4);
                hs.push(h_out(&r.render(&rays, &opts).expect("render")));
            }
            println!("{path} render {name}: {:016x}", fnv(hs.into_iter()));
        }
        // Training: 3 steps, chunked, with and without an occupancy grid / early stop.
        let v = &views[0];
        let rays = v.camera().rays(1e-4).slice(0, 700);
        let target: Vec<[f32; 3]> = (0..rays.len())
            .map(|i| [(i % 7) as f32 / 7.0, 0.5, (i % 3) as f32 / 3.0])
            .collect();
        for (name, stop) in [("plain", false), ("stop", true)] {
            let mut t =
                Trainer::with_options(&ctx, &model, NumericMode::Robust, MlpChoice::Portable)
                    .expect("trainer");
            if stop {
                t.set_early_stop(0.01, 8).expect("stop");
            }
            let q = t.chunk_quantum();
            t.set_chunk(TrainChunk::Fixed(q * 2)).expect("chunk");
            let mut losses = vec![];
            for s in 0..3 {
                losses.extend(t.gradients(&rays, &target, Some(7 + s)).expect("grad"));
                t.adam_step(&AdamConfig::default()).expect("adam");
            }
            let m = t.model().expect("model");
            let h = fnv(m
                .named_tensors()
                .into_iter()
                .flat_map(|(_, _, d)| d.iter().map(|x| x.to_bits() as u64).collect::<Vec<_>>())
                .chain(losses.iter().map(|x| x.to_bits())));
            println!("{path} train {name}: {h:016x} ws {}", t.workspace_bytes());
        }
    }
    let _ = std::fs::remove_dir_all(&tmp);
}
