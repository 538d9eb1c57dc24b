//! `nerfpp train`: the official two-level training loop on the GPU, with a progress bar, a
//! metrics log, periodic held-out PSNR and atomic checkpoints; `--resume` continues a run.

use anyhow::Context as _;
use indicatif::{ProgressBar, ProgressStyle};

use super::TrainArgs;
use nerfpp::train::{LoopOptions, TrainConfig};

pub fn run(a: TrainArgs) -> anyhow::Result<()> {
    // A resumed run starts from its own settings; flags and --config override them (and
    // nerfpp::train::run refuses what would change the run).
    let mut job = nerfpp::job::Training {
        data: a.data.clone(),
        out: a.out.clone(),
        config: config(&a, None)?,
        options: LoopOptions {
            minutes: a.minutes,
            stop_after: None,
            resume: a.resume,
            mlp: a.mlp.into(),
            train_chunk: a.train_chunk,
        },
    };
    let data = job.images()?;
    let ctxs = match &a.devices {
        Some(list) => a.device.contexts(list)?,
        None => vec![a.device.context()?],
    };
    let ctx = ctxs[0].clone();
    // A new run on several devices sums its steps in one group per device unless told.
    if a.sum_groups.is_none() && !continues_a_run(&a) && job.config.sum_groups == 1 {
        job.config.sum_groups = ctxs.len();
    }
    // A new run with a time budget and no --preset: the preset that budget suits here.
    if let Some(minutes) = a.minutes.filter(|_| picks_preset(&a)) {
        let pick = nerfpp::train::pick_preset(&ctx, minutes, a.mlp.into())
            .context("measuring the device to pick a preset for --minutes")?;
        eprintln!("{} (--preset names one)", pick.describe());
        if pick.preset != job.config.preset {
            job.config = config(&a, Some(pick.preset))?;
        }
    }
    let cfg = &job.config;
    // By steps, or (a time budget) by the training clock's seconds against the deadline.
    let budget = a.minutes.or(cfg.minutes).map(|m| (m * 60.0).ceil() as u64);
    let pb = ProgressBar::new(budget.unwrap_or(cfg.step_cap()));
    let template = match budget {
        Some(_) => "{bar:30} {pos}/{len} s  {msg} [{elapsed_precise}]",
        None => "{bar:30} {pos}/{len} {msg} [{elapsed_precise} ETA {eta}]",
    };
    pb.set_style(
        ProgressStyle::with_template(template)
            .expect("template")
            .progress_chars("=> "),
    );
    let t0 = std::time::Instant::now();
    let mut last_test = None;
    let mut last_step = 0u64;
    let model = job.run_on(&ctxs, &data, &mut |r| {
        last_step = r.step;
        if r.test_psnr.is_some() {
            last_test = r.test_psnr;
        }
        pb.set_position(match budget {
            Some(_) => r.clock as u64,
            None => r.step,
        });
        let levels: Vec<String> = r
            .loss
            .iter()
            .zip(&r.psnr)
            .map(|(l, p)| format!("{l:.4}/{p:.2}dB"))
            .collect();
        pb.set_message(format!(
            "{}loss/PSNR {}  {:.0} rays/s{}",
            budget
                .map(|_| format!("step {}  ", r.step))
                .unwrap_or_default(),
            levels.join(" "),
            r.rays_per_s,
            last_test
                .map(|t| format!("  test {t:.2} dB"))
                .unwrap_or_default()
        ));
    })?;
    pb.finish_and_clear();
    drop(model);
    println!(
        "trained to step {last_step} in {:.1} s on {} (peak device memory {:.1} MiB) -> {} (metrics: {})",
        t0.elapsed().as_secs_f64(),
        ctx.info().name,
        ctx.peak_bytes() as f64 / (1u64 << 20) as f64,
        a.out.join("model.safetensors").display(),
        a.out.join("metrics.jsonl").display()
    );
    Ok(())
}

/// Whether the run's preset is picked for its budget: a new run (not one `--resume`
/// continues) with neither `--preset` nor `--config` (whose fields may set the model).
fn picks_preset(a: &TrainArgs) -> bool {
    a.preset.is_none() && a.config.is_none() && !continues_a_run(a)
}

/// Whether `--resume` finds a run to continue in `--out` (its train.json); without one a
/// `--resume` run starts new.
fn continues_a_run(a: &TrainArgs) -> bool {
    a.resume && nerfpp::train::RunPaths::new(&a.out).config.is_file()
}

/// The run's settings: the saved run's (`--resume`) or the preset's (`preset`, else
/// `--preset`, else [`nerfpp::train::DEFAULT_PRESET`]), then `--config`'s fields, then the flags.
fn config(a: &TrainArgs, preset: Option<&str>) -> anyhow::Result<TrainConfig> {
    let paths = nerfpp::train::RunPaths::new(&a.out);
    let saved = if continues_a_run(a) {
        nerfpp::train::saved_config(&paths)?
    } else {
        None
    };
    let cfg = if let Some(c) = saved {
        if let Some(s) = a.schedule.map(nerfpp::train::Schedule::from) {
            anyhow::ensure!(
                s == c.schedule,
                "--resume: the run in {} has schedule `{}`, not `{}` (leave --schedule out)",
                a.out.display(),
                c.schedule.name(),
                s.name()
            );
        }
        if let Some(p) = &a.preset {
            anyhow::ensure!(
                *p == c.preset,
                "--resume: the run in {} is preset `{}`, not `{p}` (leave --preset out)",
                a.out.display(),
                c.preset
            );
        }
        c
    } else {
        let name = preset
            .or(a.preset.as_deref())
            .unwrap_or(nerfpp::train::DEFAULT_PRESET);
        let schedule = a
            .schedule
            .map(Into::into)
            .unwrap_or(nerfpp::train::Schedule::Default);
        // Its `iters` is the preset's horizon: no step cap with --minutes (the library's
        // rule, TrainConfig::step_cap); --iters or --config may still give one.
        TrainConfig::preset_with(name, schedule).with_context(|| {
            let names: Vec<&str> = nerfpp::train::PRESETS.iter().map(|p| p.0).collect();
            format!("unknown preset `{name}` ({})", names.join(", "))
        })?
    };
    let mut cfg = match &a.config {
        Some(p) => with_config_file(cfg, p)?,
        None => cfg,
    };
    apply_flags(&mut cfg, a)?;
    Ok(cfg)
}

/// `--config`: the fields the file gives override `cfg`'s.
fn with_config_file(cfg: TrainConfig, p: &std::path::Path) -> anyhow::Result<TrainConfig> {
    let text = nerfpp::io::bounded::read_text(p)
        .with_context(|| format!("cannot read {}", p.display()))?;
    // Fields given in the file override the preset's.
    let mut base = serde_json::to_value(&cfg)?;
    let over: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("{}: not JSON", p.display()))?;
    let obj = over
        .as_object()
        .with_context(|| format!("{}: expected an object of config fields", p.display()))?;
    for (k, v) in obj {
        anyhow::ensure!(
            base.get(k).is_some(),
            "{}: unknown field `{k}`",
            p.display()
        );
        base[k] = v.clone();
    }
    serde_json::from_value(base).with_context(|| format!("{}: invalid config", p.display()))
}

/// The flags that override a setting.
fn apply_flags(cfg: &mut TrainConfig, a: &TrainArgs) -> anyhow::Result<()> {
    if let Some(v) = a.iters {
        cfg.iters = Some(v);
    }
    if let Some(v) = a.sum_groups {
        cfg.sum_groups = v;
    }
    if let Some(v) = a.rays {
        cfg.n_rand = v;
    }
    if let Some(v) = a.rays_from {
        cfg.rays_from = v.into();
    }
    if let Some(v) = a.lr {
        cfg.lr = v;
    }
    if let Some(v) = a.seed {
        cfg.seed = v;
    }
    if let Some(v) = a.numeric.map(nerfpp::model::NumericMode::from) {
        cfg.numeric = v;
    }
    if let Some(v) = a.checkpoint_every {
        cfg.checkpoint_every = v;
    }
    if let Some(v) = a.eval_every {
        cfg.eval_every = v;
    }
    if let Some(b) = &a.background {
        cfg.model.background =
            nerfpp::model::Background::Colour(super::parse_rgb("--background", b)?);
        // A new bounded run trains with the occupancy grid unless a grid was asked for.
        if !a.resume && a.grid.is_none() && cfg.grid.res == 0 {
            cfg.grid = nerfpp::train::GridConfig::bounded_default();
        }
    }
    if let Some(v) = a.grid {
        cfg.grid.res = v;
    }
    if let Some(v) = a.early_stop {
        cfg.early_stop = v;
    }
    if let Some(v) = a.segment {
        cfg.segment = v;
    }
    if let Some(v) = a.grid_warmup {
        cfg.grid.warmup = v;
    }
    if let Some(v) = a.grid_every {
        cfg.grid.every = v;
    }
    if let Some(v) = a.grid_alpha {
        cfg.grid.alpha = v;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use clap::Parser;

    /// The step cap of a new run with these flags, its --minutes taken as `train::run` takes
    /// them (the run's horizon).
    fn step_cap(args: &[&str]) -> u64 {
        // A new run: nothing is read from --out or --data.
        let mut argv = vec!["nerfpp", "train", "--data", "d", "--out", "no-such-run"];
        argv.extend_from_slice(args);
        match super::super::Cli::parse_from(argv).command {
            super::super::Command::Train(a) => {
                let mut cfg = super::config(&a, None).expect("config");
                cfg.minutes = a.minutes;
                cfg.step_cap()
            }
            _ => unreachable!("train"),
        }
    }

    /// A new run's preset is picked for its --minutes only where neither --preset nor
    /// --config gives the model.
    #[test]
    fn only_a_new_run_that_names_no_preset_is_picked_one() {
        let picks = |args: &[&str]| {
            let mut argv = vec!["nerfpp", "train", "--data", "d", "--out", "no-such-run"];
            argv.extend_from_slice(args);
            match super::super::Cli::parse_from(argv).command {
                super::super::Command::Train(a) => super::picks_preset(&a),
                _ => unreachable!("train"),
            }
        };
        assert!(picks(&["--minutes", "15"]));
        assert!(picks(&["--minutes", "15", "--resume"]), "nothing to resume");
        assert!(!picks(&["--minutes", "15", "--preset", "tiny"]));
        assert!(!picks(&["--minutes", "15", "--config", "c.json"]));
    }

    /// An unknown preset is refused with the names of the presets there are.
    #[test]
    fn an_unknown_preset_names_the_presets() {
        let argv = [
            "nerfpp",
            "train",
            "--data",
            "d",
            "--out",
            "no-such-run",
            "--preset",
            "huge",
        ];
        let super::super::Command::Train(a) = super::super::Cli::parse_from(argv).command else {
            unreachable!("train")
        };
        let e = super::config(&a, None).expect_err("refused").to_string();
        assert_eq!(e, "unknown preset `huge` (paper, small, tiny)");
    }

    /// A time budget ends the run, not the preset's step count; --iters still caps it.
    #[test]
    fn minutes_without_iters_have_no_step_cap() {
        let preset = nerfpp::train::TrainConfig::preset_steps("tiny").expect("tiny");
        assert_eq!(step_cap(&[]), preset);
        assert_eq!(step_cap(&["--minutes", "15"]), u64::MAX);
        assert_eq!(step_cap(&["--minutes", "15", "--iters", "700"]), 700);
        assert_eq!(step_cap(&["--iters", "700"]), 700);
    }
}
