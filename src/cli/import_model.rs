//! `nerfpp import-model`: an official NeRF++ checkpoint to a nerfpp model file (tensors
//! bit-identical, architecture from args.txt, autoexposure kept in the metadata), and with
//! `--run` a run folder that `train --resume` continues with the official Adam state.

use super::ImportModelArgs;

pub fn run(a: ImportModelArgs) -> anyhow::Result<()> {
    let ckpt = nerfpp::model::pth::read(&a.checkpoint, a.args.as_deref())?;
    for w in &ckpt.warnings {
        eprintln!("warning: {w}");
    }
    if a.args.is_none() && !ckpt.model.metadata.contains_key("config") {
        eprintln!("note: --args names the run's args.txt where it is kept elsewhere");
    }
    ckpt.model.save(&a.out)?;
    let c = &ckpt.model.config;
    println!(
        "{} -> {}: {} levels ({} samples), {}x{} MLPs, {} parameters{}{}",
        a.checkpoint.display(),
        a.out.display(),
        c.cascade_samples.len(),
        c.cascade_samples
            .iter()
            .map(|s| s.to_string())
            .collect::<Vec<_>>()
            .join("+"),
        c.netdepth,
        c.netwidth,
        ckpt.model.n_params(),
        ckpt.model
            .metadata
            .get("autoexpo_params")
            .map(|_| ", autoexposure parameters in the metadata")
            .unwrap_or_default(),
        ckpt.adam
            .as_ref()
            .map(|s| format!(", Adam state at step {}", s.step))
            .unwrap_or_default()
    );
    if let Some(dir) = &a.run {
        let cfg = nerfpp::train::import_official_run(dir, &ckpt)?;
        println!(
            "run folder {}: step {}, lr {}, {} rays per step; continue with `nerfpp train --data DATA --out {} --resume --iters N`",
            dir.display(),
            ckpt.adam.as_ref().map(|s| s.step).unwrap_or(0),
            cfg.lr,
            cfg.n_rand,
            dir.display()
        );
    }
    Ok(())
}
