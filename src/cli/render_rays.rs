//! `nerfpp render-rays`: rays JSON in, per-level results JSON out (oracle key names).

use anyhow::Context as _;

use super::RenderRaysArgs;
use nerfpp::model::Model;

pub fn run(args: RenderRaysArgs) -> anyhow::Result<()> {
    let model = args.tuning.with_samples(Model::load(&args.model)?)?;
    let rays = nerfpp::rays_json::load(&args.rays)?;
    nerfpp::nerf::check_rays(&rays).with_context(|| format!("{}", args.rays.display()))?;
    let opts = args.tuning.options(args.debug, &model);
    let mut out = if args.cpu_reference {
        nerfpp::reference::render::render_mode(&model, &rays, opts.numeric)?
    } else {
        let ctx = args.device.context()?;
        let mut r = nerfpp::nerf::Renderer::new(&ctx, &model, &opts)?;
        r.render(&rays, &opts)?
    };
    if !args.debug {
        out.strip_debug();
    }
    let text = serde_json::to_string(&out)?;
    nerfpp::io::write_atomic(&args.out, text.as_bytes())
        .with_context(|| format!("cannot write {}", args.out.display()))?;
    eprintln!(
        "rendered {} rays through {} levels -> {}",
        rays.len(),
        out.levels.len(),
        args.out.display()
    );
    Ok(())
}
