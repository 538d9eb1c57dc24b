//! `nerfpp render-rays`: rays JSON in, per-level results JSON out (oracle key names), through
//! the library's [`nerfpp::job::RaysRender`].

use super::RenderRaysArgs;

pub fn run(args: RenderRaysArgs) -> anyhow::Result<()> {
    let job = nerfpp::job::RaysRender {
        model: args.model.clone(),
        rays: args.rays.clone(),
        out: args.out.clone(),
        debug: args.debug,
        tuning: args.tuning.settings(),
    };
    let ctx = match args.cpu_reference {
        true => None,
        false => Some(args.device.context()?),
    };
    let out = job.run(ctx.as_ref())?;
    eprintln!(
        "rendered {} rays through {} levels -> {}",
        out.levels.first().map_or(0, |l| l.rgb.len()),
        out.levels.len(),
        args.out.display()
    );
    Ok(())
}
