//! Experiment: the coarse level's foreground σ from a density lattice of its own net instead of
//! its MLP, on the CPU twin. PSNR of the last level to the exact twin render and to the images.
//! `cargo run --release --example lattice_coarse -- MODEL DATA RES [VIEWS] [STRIDE]`

use nerfpp::gpu::{Context, ContextDesc};
use nerfpp::model::{Model, Volume};
use nerfpp::nerf::lattice::{DensityLattice, FgLattice};
use nerfpp::nerf::{RenderOptions, Renderer};
use nerfpp::rays::Rays;
use nerfpp::reference::cull::Cull;
use nerfpp::reference::render::render_culled;

fn main() -> anyhow::Result<()> {
    let a: Vec<String> = std::env::args().collect();
    anyhow::ensure!(
        a.len() >= 4,
        "usage: lattice_coarse MODEL DATA RES [VIEWS] [STRIDE]"
    );
    let model = Model::load(a[1].as_ref())?;
    let res: u32 = a[3].parse()?;
    let n_views: usize = a.get(4).map_or(Ok(2), |s| s.parse())?;
    let stride: usize = a.get(5).map_or(Ok(4), |s| s.parse())?;
    anyhow::ensure!(stride >= 1, "STRIDE {stride}: at least 1");
    let ds = nerfpp::scene::formats::read(
        a[2].as_ref(),
        nerfpp::scene::formats::Format::Auto,
        &Default::default(),
    )?;
    let images = nerfpp::train::load_images(&ds.splits["test"], [1.0; 3])?;
    let ctx = Context::new(&ContextDesc::from_env()?)?;
    let r = Renderer::new(&ctx, &model, &RenderOptions::default())?;
    let t = std::time::Instant::now();
    let pts = FgLattice::new(res);
    let s = r.sigma(0, Volume::Fg, &pts.points)?;
    let lat = DensityLattice::from_sigma(&pts, &s).map_err(anyhow::Error::msg)?;
    eprintln!(
        "lattice {res}: {} points in {:.1} s",
        pts.points.len(),
        t.elapsed().as_secs_f64()
    );
    let mode = model.numeric_mode();
    let (mut p_ex, mut p_lat, mut p_ex_gt) = (0.0, 0.0, 0.0);
    for img in images.iter().take(n_views) {
        let all = img.view.camera().rays(1e-4);
        let keep: Vec<usize> = (0..all.len()).step_by(stride).collect();
        let rays = Rays {
            origin: keep.iter().map(|&i| all.origin[i]).collect(),
            dir: keep.iter().map(|&i| all.dir[i]).collect(),
            min_depth: keep.iter().map(|&i| all.min_depth[i]).collect(),
        };
        let gt: Vec<[f64; 3]> = keep.iter().map(|&i| img.rgb[i].map(f64::from)).collect();
        let st = nerfpp::reference::mlp_fwd::Storage::F64;
        let ex = render_culled(&model, &rays, mode, st, &Cull::default())?;
        let la = render_culled(
            &model,
            &rays,
            mode,
            st,
            &Cull {
                coarse_lattice: std::slice::from_ref(&lat),
                ..Default::default()
            },
        )?;
        let last = |o: &nerfpp::output::RenderOutput| {
            o.levels
                .last()
                .map(|l| l.rgb.clone())
                .ok_or_else(|| anyhow::anyhow!("the twin rendered no level"))
        };
        let (e, l) = (&last(&ex)?, &last(&la)?);
        let (a1, a2, a3) = (
            nerfpp::metrics::psnr(l, e, None).expect("same sizes"),
            nerfpp::metrics::psnr(e, &gt, None).expect("same sizes"),
            nerfpp::metrics::psnr(l, &gt, None).expect("same sizes"),
        );
        println!("view: lattice to exact {a1:.2} dB; to images exact {a2:.4}, lattice {a3:.4}");
        p_ex += a1;
        p_ex_gt += a2;
        p_lat += a3;
    }
    let n = n_views as f64;
    println!(
        "mean: lattice {res} to exact {:.2} dB; images: exact {:.4} lattice {:.4} dB",
        p_ex / n,
        p_ex_gt / n,
        p_lat / n
    );
    Ok(())
}
