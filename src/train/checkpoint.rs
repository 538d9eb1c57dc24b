//! Checkpoints of a run folder: one unit (the step's model and optimizer files committed by a
//! manifest), resume with the run's own settings, the metrics log cut back to the checkpoint,
//! and run folders that continue an official run.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::model::Model;
use crate::nerf::train_step::Trainer;
use crate::nerf::{RenderError, Setting};

use super::opt_err;
use super::optim_file::OptimFile;
#[cfg(test)]
use super::written::is_checkpoint_name;
use super::written::{self, file_name_in};
use super::TrainConfig;
use crate::nerf::occupancy::Occupancy;

/// Files of a run folder. A checkpoint is one unit: the step-named model and optimizer files in
/// `checkpoints/`, committed by the manifest `checkpoint.json` that names both (written last,
/// atomically). `model.safetensors` at the top is the latest committed model, for users.
pub struct RunPaths {
    pub dir: PathBuf,
    pub model: PathBuf,
    pub config: PathBuf,
    pub metrics: PathBuf,
    pub manifest: PathBuf,
    pub checkpoints: PathBuf,
    /// `checkpoints/written.json`: the checkpoint files this run wrote and has not removed
    /// (recorded before each is written), the only ones it ever deletes.
    pub written: PathBuf,
}

impl RunPaths {
    pub fn new(dir: &Path) -> Self {
        Self {
            dir: dir.to_path_buf(),
            model: dir.join("model.safetensors"),
            config: dir.join("train.json"),
            metrics: dir.join("metrics.jsonl"),
            manifest: dir.join("checkpoint.json"),
            checkpoints: dir.join("checkpoints"),
            written: dir.join("checkpoints").join("written.json"),
        }
    }

    fn model_at(&self, step: u32) -> PathBuf {
        self.checkpoints
            .join(format!("model_{step:08}.safetensors"))
    }

    fn optim_at(&self, step: u32) -> PathBuf {
        self.checkpoints
            .join(format!("optim_{step:08}.safetensors"))
    }
}

/// The manifest that commits a checkpoint.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    pub step: u32,
    /// Paths relative to the run folder.
    pub model: String,
    pub optim: String,
}

/// Writes a checkpoint: the step's model and optimizer files (each atomic), then the manifest
/// naming them (atomic: before it lands the previous checkpoint stays committed), then the
/// top-level `model.safetensors`; files of older checkpoints are removed last.
pub fn save_checkpoint(
    trainer: &Trainer,
    cfg: &TrainConfig,
    paths: &RunPaths,
    train_seconds: f64,
) -> Result<(), RenderError> {
    let (m, v, step) = trainer.optimizer_state()?;
    write_checkpoint(
        paths,
        cfg,
        trainer.model()?,
        &m,
        &v,
        (step, train_seconds),
        trainer.occupancy(),
    )
}

/// Writes the checkpoint of `model` with its Adam moments `m`, `v` (arena layout) at `step`,
/// after `train_seconds` of the run's training clock (see [`save_checkpoint`]).
pub fn write_checkpoint(
    paths: &RunPaths,
    cfg: &TrainConfig,
    mut model: Model,
    m: &[[f32; 4]],
    v: &[[f32; 4]],
    (step, train_seconds): (u32, f64),
    grid: Option<&Occupancy>,
) -> Result<(), RenderError> {
    // Never a linked folder: the files written and removed there stay inside the run folder.
    crate::io::owned::create_dir(&paths.checkpoints).map_err(|e| opt_err(&paths.checkpoints, e))?;
    // Recorded before they are written: a run killed half-way removes them at its next
    // checkpoint, and no file it did not write is ever removed.
    let mut written = written::read(&paths.written);
    if written.is_empty() {
        if let Some(m) = committed_manifest(paths) {
            written.extend([m.model, m.optim].iter().filter_map(|p| file_name_in(p)));
        }
    }
    for f in [paths.model_at(step), paths.optim_at(step)] {
        let name = f
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        if !written.contains(&name) {
            written.push(name);
        }
    }
    written::write(&paths.written, &written)?;
    let mut meta = std::collections::HashMap::new();
    meta.insert("step".to_string(), step.to_string());
    // The run's training clock, which the horizon schedule and --minutes continue from.
    meta.insert("train_seconds".to_string(), format!("{train_seconds:?}"));
    meta.insert("seed".to_string(), cfg.seed.to_string());
    let (mb, vb): (&[u8], &[u8]) = (bytemuck::cast_slice(m), bytemuck::cast_slice(v));
    let optim = paths.optim_at(step);
    let err = |e: safetensors::SafeTensorError| opt_err(&optim, format!("optimizer state: {e}"));
    let tensor = |data, len| {
        safetensors::tensor::TensorView::new(safetensors::Dtype::F32, vec![len, 4], data)
            .map_err(err)
    };
    let mut views = vec![
        ("adam_m".to_string(), tensor(mb, m.len())?),
        ("adam_v".to_string(), tensor(vb, v.len())?),
    ];
    // The occupancy grid the next step leaves samples out by (resume continues with it).
    let (fg_words, bg_words): (Vec<u32>, Vec<u32>) =
        grid.map(|g| (g.words(), g.bg_words())).unwrap_or_default();
    if let Some(g) = grid {
        meta.insert("grid_res".into(), g.res.to_string());
        meta.insert("grid_sigma_fg".into(), g.sigma_below[0].to_string());
        meta.insert("grid_sigma_bg".into(), g.sigma_below[1].to_string());
        let levels = g.levels.len();
        for (name, words) in [("grid_fg", &fg_words), ("grid_bg", &bg_words)] {
            let view = safetensors::tensor::TensorView::new(
                safetensors::Dtype::U32,
                vec![levels, words.len() / levels.max(1)],
                bytemuck::cast_slice(words),
            )
            .map_err(err)?;
            views.push((name.to_string(), view));
        }
    }
    let bytes = safetensors::serialize(views, Some(meta)).map_err(err)?;
    crate::io::write_atomic(&optim, &bytes).map_err(|e| opt_err(&optim, e))?;
    model
        .metadata
        .insert("numeric_mode".into(), cfg.numeric.name().into());
    model.metadata.insert("step".into(), step.to_string());
    model.metadata.insert("preset".into(), cfg.preset.clone());
    let model_file = paths.model_at(step);
    model.save(&model_file)?;
    let rel = |p: &Path| {
        p.strip_prefix(&paths.dir)
            .unwrap_or(p)
            .to_string_lossy()
            .into_owned()
    };
    let manifest = Manifest {
        step,
        model: rel(&model_file),
        optim: rel(&optim),
    };
    let text = serde_json::to_string_pretty(&manifest).expect("manifest serialises");
    crate::io::write_atomic(&paths.manifest, text.as_bytes())
        .map_err(|e| opt_err(&paths.manifest, e))?;
    publish_model(&model_file, &paths.model)?;
    remove_stale(paths, &manifest);
    Ok(())
}

/// Points the top-level `model.safetensors` at a committed model file: a hard link renamed into
/// place (atomic, no copy), or an atomic copy where links are not supported.
fn publish_model(src: &Path, dst: &Path) -> Result<(), RenderError> {
    let tmp = crate::io::temp_name(dst);
    let _ = std::fs::remove_file(&tmp);
    let linked = std::fs::hard_link(src, &tmp)
        .and_then(|()| std::fs::rename(&tmp, dst))
        .and_then(|()| crate::io::sync_dir(dst));
    if linked.is_ok() {
        return Ok(());
    }
    let _ = std::fs::remove_file(&tmp);
    let bytes = crate::io::bounded::read(src, crate::io::bounded::MAX_BINARY_BYTES)
        .map_err(|e| opt_err(src, e))?;
    crate::io::write_atomic(dst, &bytes).map_err(|e| opt_err(dst, e))
}

/// The committed manifest, where there is a readable one.
fn committed_manifest(paths: &RunPaths) -> Option<Manifest> {
    let text = crate::io::bounded::read_text(&paths.manifest).ok()?;
    serde_json::from_str(&text).ok()
}

/// Removes the checkpoint files this run recorded as written that the manifest no longer
/// names (older steps, a killed write's), and temporary files a killed write left
/// ([`written::remove_unkept`]).
fn remove_stale(paths: &RunPaths, keep: &Manifest) {
    let keep: Vec<String> = [&keep.model, &keep.optim]
        .iter()
        .filter_map(|p| file_name_in(p))
        .collect();
    written::remove_unkept(&paths.checkpoints, &paths.written, &keep);
    crate::io::remove_temp_files(&paths.dir);
    crate::io::remove_temp_files(&paths.checkpoints);
}

/// The settings a run was started with (`train.json`), where the folder has them.
pub fn saved_config(paths: &RunPaths) -> Result<Option<TrainConfig>, RenderError> {
    if !paths.config.is_file() {
        return Ok(None);
    }
    let text =
        crate::io::bounded::read_text(&paths.config).map_err(|e| opt_err(&paths.config, e))?;
    serde_json::from_str(&text)
        .map(Some)
        .map_err(|e| opt_err(&paths.config, format!("not a training configuration: {e}")))
}

/// A committed checkpoint as resume reads it.
pub struct Checkpoint {
    pub model: Model,
    pub adam_m: Vec<[f32; 4]>,
    pub adam_v: Vec<[f32; 4]>,
    pub step: u32,
    /// The run's training clock at the checkpoint (0 in runs of an older nerfpp).
    pub train_seconds: f64,
    /// The occupancy grid in use at the checkpoint (occupancy-guided training).
    pub grid: Option<Occupancy>,
}

/// Reads the run's committed checkpoint (`None` where the run has none yet), checking that the
/// model and the optimizer state are of the manifest's step. A run folder of an older nerfpp
/// (`model.safetensors` + `optim.safetensors`, no manifest) is read when both files agree.
pub fn load_checkpoint(paths: &RunPaths) -> Result<Option<Checkpoint>, RenderError> {
    let (model_path, optim_path, step) = if paths.manifest.is_file() {
        let text = crate::io::bounded::read_text(&paths.manifest)
            .map_err(|e| opt_err(&paths.manifest, e))?;
        let m: Manifest = serde_json::from_str(&text)
            .map_err(|e| opt_err(&paths.manifest, format!("not a checkpoint manifest: {e}")))?;
        let inside = |p: &str| -> Result<PathBuf, RenderError> {
            let rel = Path::new(p);
            if rel.is_absolute()
                || rel
                    .components()
                    .any(|c| !matches!(c, std::path::Component::Normal(_)))
            {
                return Err(opt_err(
                    &paths.manifest,
                    format!("`{p}` is not a path inside the run folder"),
                ));
            }
            Ok(paths.dir.join(rel))
        };
        (inside(&m.model)?, inside(&m.optim)?, Some(m.step))
    } else {
        let legacy = paths.dir.join("optim.safetensors");
        if !paths.model.is_file() && !legacy.is_file() {
            return Ok(None);
        }
        (paths.model.clone(), legacy, None)
    };
    let model = Model::load(&model_path)?;
    // One read of the optimizer file for its moments, grid and clock.
    let optim = OptimFile::read(&optim_path)?;
    let (adam_m, adam_v, optim_step) = optim.moments()?;
    let model_step: Option<u32> = model.metadata.get("step").and_then(|s| s.parse().ok());
    let want = step.unwrap_or(optim_step);
    if model_step != Some(want) || optim_step != want {
        return Err(opt_err(&paths.dir, format!(
            "the checkpoint does not match: model {} is at step {}, optimizer state {} at step {optim_step}{}; the run cannot resume exactly (start a new run, or train from the model with a fresh optimizer in another folder)",
            model_path.display(),
            model_step.map(|s| s.to_string()).unwrap_or_else(|| "?".into()),
            optim_path.display(),
            step.map(|s| format!(", manifest at step {s}")).unwrap_or_default()
        )));
    }
    let grid = optim.grid()?;
    let train_seconds = optim.clock()?;
    Ok(Some(Checkpoint {
        model,
        adam_m,
        adam_v,
        step: want,
        train_seconds,
        grid,
    }))
}

/// Keeps the lines of `metrics.jsonl` up to `step` (a killed run appended steps past its last
/// checkpoint, and may have left half a line): rewritten atomically.
pub fn truncate_metrics(path: &Path, step: u64) -> Result<(), RenderError> {
    // The log is the run's own: a link or someone's file there is refused, not replaced.
    let text = match crate::io::owned::read_own_text(path) {
        Ok(Some(t)) => t,
        Ok(None) => return Ok(()),
        Err(e) => return Err(opt_err(path, e)),
    };
    let mut kept = String::with_capacity(text.len());
    for line in text.lines() {
        let s = serde_json::from_str::<serde_json::Value>(line)
            .ok()
            .and_then(|v| v["step"].as_u64());
        match s {
            Some(s) if s <= step => {
                kept.push_str(line);
                kept.push('\n');
            }
            _ => break,
        }
    }
    if kept.len() != text.len() {
        crate::io::write_atomic(path, kept.as_bytes()).map_err(|e| opt_err(path, e))?;
    }
    Ok(())
}

/// The settings a resumed run continues with: `saved` (the run's `train.json`) where
/// `requested` differs only in what is safe to change (`iters`, `checkpoint_every`,
/// `eval_every`: taken from `requested`, each change returned as a note); any other difference
/// is an error naming the setting, since the run would no longer be the one it resumes.
pub fn resume_config(
    saved: &TrainConfig,
    requested: &TrainConfig,
    saved_path: &Path,
) -> Result<(TrainConfig, Vec<String>), RenderError> {
    let mut notes = Vec::new();
    let fixed: [(&str, String, String); 12] = [
        ("preset", saved.preset.clone(), requested.preset.clone()),
        (
            "sum_groups",
            saved.sum_groups.to_string(),
            requested.sum_groups.to_string(),
        ),
        (
            "model",
            format!("{:?}", saved.model),
            format!("{:?}", requested.model),
        ),
        (
            "rays (n_rand)",
            saved.n_rand.to_string(),
            requested.n_rand.to_string(),
        ),
        (
            "rays_from",
            saved.rays_from.name().to_string(),
            requested.rays_from.name().to_string(),
        ),
        ("lr", saved.lr.to_string(), requested.lr.to_string()),
        (
            "lrate_decay_factor / lrate_decay_steps",
            format!("{} / {}", saved.lrate_decay_factor, saved.lrate_decay_steps),
            format!(
                "{} / {}",
                requested.lrate_decay_factor, requested.lrate_decay_steps
            ),
        ),
        ("seed", saved.seed.to_string(), requested.seed.to_string()),
        (
            "early_stop / segment",
            format!("{} / {}", saved.early_stop, saved.segment),
            format!("{} / {}", requested.early_stop, requested.segment),
        ),
        (
            "min_depth",
            saved.min_depth.to_string(),
            requested.min_depth.to_string(),
        ),
        (
            "numeric",
            saved.numeric.name().to_string(),
            requested.numeric.name().to_string(),
        ),
        (
            "grid (res / warmup / every / alpha)",
            format!("{:?}", saved.grid),
            format!("{:?}", requested.grid),
        ),
    ];
    for (name, a, b) in fixed {
        if a != b {
            return Err(RenderError::setting(
                Setting::Resume,
                "",
                format!(
                    "{name} is {a} in {} but {b} was asked for; a resumed run keeps its settings (leave the flag out, or train into a new folder)",
                    saved_path.display()
                ),
            ));
        }
    }
    let mut cfg = saved.clone();
    // The settings a resume may change: each change is noted.
    fn safe<T: PartialEq + Clone>(
        notes: &mut Vec<String>,
        name: &str,
        requested: &T,
        slot: &mut T,
        show: impl Fn(&T) -> String,
    ) {
        if slot != requested {
            notes.push(format!(
                "resuming: {name} changed from {} to {}",
                show(slot),
                show(requested)
            ));
            *slot = requested.clone();
        }
    }
    let horizon = |n: &Option<u64>| n.map_or("the preset's horizon".to_string(), |n| n.to_string());
    safe(
        &mut notes,
        "iters",
        &requested.iters,
        &mut cfg.iters,
        horizon,
    );
    let int = |n: &u64| n.to_string();
    safe(
        &mut notes,
        "checkpoint_every",
        &requested.checkpoint_every,
        &mut cfg.checkpoint_every,
        int,
    );
    safe(
        &mut notes,
        "eval_every",
        &requested.eval_every,
        &mut cfg.eval_every,
        int,
    );
    Ok((cfg, notes))
}

/// Makes `dir` a run folder that continues an official run: `train.json` from the official
/// `args.txt` (learning rate and schedule, rays per step; numeric mode official) and a committed
/// checkpoint holding the model and its Adam moments at the official step, so that
/// `nerfpp train --resume` continues it.
pub fn import_official_run(
    dir: &Path,
    ckpt: &crate::model::pth::OfficialCheckpoint,
) -> Result<TrainConfig, RenderError> {
    let adam = ckpt.adam.as_ref().ok_or(RenderError::NoOptimizerState)?;
    let paths = RunPaths::new(dir);
    std::fs::create_dir_all(dir).map_err(|e| opt_err(dir, e))?;
    let _lock = crate::lock::FolderLock::exclusive(dir, "import-model (a run)")?;
    // Any trace of a run (its settings, a checkpoint of this nerfpp or an older one, a model)
    // is kept: the import never writes over a run.
    let legacy = paths.dir.join("optim.safetensors");
    if let Some(p) = [&paths.manifest, &paths.config, &paths.model, &legacy]
        .into_iter()
        .find(|p| p.exists())
    {
        return Err(opt_err(
            dir,
            format!(
                "already holds a training run ({} exists): import into an empty folder",
                p.display()
            ),
        ));
    }
    let mut cfg = TrainConfig::preset_with("tiny", super::Schedule::Official).expect("preset");
    cfg.preset = "official".into();
    cfg.model = ckpt.model.config.clone();
    cfg.numeric = crate::model::NumericMode::Official;
    if let Some(a) = &ckpt.args {
        let e = RenderError::Model;
        if let Some(v) = a.num::<f64>("lrate").map_err(e)? {
            cfg.lr = v;
        }
        if let Some(v) = a.num::<usize>("N_rand").map_err(e)? {
            cfg.n_rand = v;
        }
        if let Some(v) = a.num::<f64>("lrate_decay_factor").map_err(e)? {
            cfg.lrate_decay_factor = v;
        }
        if let Some(v) = a.num::<f64>("lrate_decay_steps").map_err(e)? {
            cfg.lrate_decay_steps = v;
        }
    }
    // The official loop's tiny run length, or past the checkpoint's step (an official run
    // has no time budget to end it).
    let tiny = TrainConfig::preset_steps("tiny").expect("preset");
    cfg.iters = Some(tiny.max(adam.step + 1));
    cfg.validate()?;
    std::fs::create_dir_all(dir).map_err(|e| opt_err(dir, e))?;
    let pack = |m: &Model| -> Result<_, RenderError> { Ok(crate::nerf::params::pack(m)?.0) };
    let step = u32::try_from(adam.step).map_err(|_| {
        RenderError::setting(
            Setting::Config("optimizer step"),
            adam.step,
            "too large for a step counter (at most 2^32 − 1)",
        )
    })?;
    let text = serde_json::to_string_pretty(&cfg).expect("config serialises");
    crate::io::write_atomic(&paths.config, text.as_bytes())
        .map_err(|e| opt_err(&paths.config, e))?;
    write_checkpoint(
        &paths,
        &cfg,
        ckpt.model.clone(),
        &pack(&adam.exp_avg)?,
        &pack(&adam.exp_avg_sq)?,
        (step, 0.0),
        None,
    )?;
    Ok(cfg)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The run's training clock travels with the checkpoint (the horizon schedule and
    /// `--minutes` continue from it on resume); an optimizer file without one reads 0.
    #[test]
    fn a_checkpoint_keeps_the_runs_training_clock() {
        let dir = std::env::temp_dir().join(format!("nerfpp-clock-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let paths = RunPaths::new(&dir);
        let cfg = TrainConfig::preset("tiny").expect("tiny");
        let model = Model::zeros(cfg.model.clone());
        let n = crate::nerf::params::pack(&model).expect("packs").0.len();
        let zeros = vec![[0f32; 4]; n];
        write_checkpoint(
            &paths,
            &cfg,
            model.clone(),
            &zeros,
            &zeros,
            (7, 123.25),
            None,
        )
        .expect("writes");
        let c = load_checkpoint(&paths)
            .expect("reads")
            .expect("a checkpoint");
        assert_eq!((c.step, c.train_seconds), (7, 123.25));
        // An older nerfpp's optimizer file: no clock.
        let bytes = safetensors::serialize(
            [(
                "adam_m",
                safetensors::tensor::TensorView::new(
                    safetensors::Dtype::F32,
                    vec![1, 4],
                    &[0u8; 16],
                )
                .expect("view"),
            )],
            None,
        )
        .expect("serialises");
        let old = dir.join("old.safetensors");
        std::fs::write(&old, bytes).expect("writes");
        assert_eq!(crate::train::optimizer_clock(&old).expect("reads"), 0.0);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn only_checkpoint_names_count_as_ours() {
        assert!(is_checkpoint_name("model_00000100.safetensors"));
        assert!(is_checkpoint_name("optim_00000100.safetensors"));
        for n in [
            "notes.txt",
            "model_100.safetensors",
            "model_00000100.safetensors.bak",
            "my_model.safetensors",
            "optim_0000010x.safetensors",
        ] {
            assert!(!is_checkpoint_name(n), "{n}");
        }
    }
}
