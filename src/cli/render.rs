//! `nerfpp render`: one view from NeRF++ intrinsics/pose text files to a PNG.

use anyhow::Context as _;

use super::RenderArgs;
use nerfpp::model::Model;
use nerfpp::reference::rays::Camera;
use nerfpp::scene::matrix_txt;

pub fn run(args: RenderArgs) -> anyhow::Result<()> {
    if args.width == 0 || args.height == 0 {
        anyhow::bail!("--width and --height must be positive");
    }
    let model = Model::load(&args.model)?;
    let k = matrix_txt::load(&args.intrinsics)?;
    matrix_txt::check_intrinsics(&k, &args.intrinsics)?;
    let c2w = matrix_txt::load(&args.pose)?;
    matrix_txt::check_pose(&c2w, &args.pose)?;
    let cam = Camera {
        width: args.width,
        height: args.height,
        intrinsics: k,
        c2w,
    };
    let rays = cam.rays(args.min_depth);
    nerfpp::nerf::check_rays(&rays).with_context(|| format!("camera {}", args.pose.display()))?;
    let ctx = args.device.context()?;
    let opts = args.tuning.options(false, &model);
    let mut r = nerfpp::nerf::Renderer::new(&ctx, &model, &opts)?;
    let t = std::time::Instant::now();
    let out = r.render(&rays, &opts)?;
    let secs = t.elapsed().as_secs_f64();
    let fine = out.levels.last().expect("at least one level");
    nerfpp::image_io::write_png(&args.out, args.width, args.height, &fine.rgb)
        .with_context(|| format!("cannot write {}", args.out.display()))?;
    println!(
        "{}x{} in {secs:.2} s ({:.0} rays/s) on {} -> {}",
        args.width,
        args.height,
        rays.len() as f64 / secs,
        ctx.info().name,
        args.out.display()
    );
    Ok(())
}
