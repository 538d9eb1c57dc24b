//! `frames.json`: what a render folder's frames came from, so that a re-run never mixes frames
//! of another model or other settings with the new ones.

use std::path::Path;

use anyhow::Context as _;

use super::RenderArgs;
use nerfpp::model::Model;
use nerfpp::scene::dataset::View;

/// What a render folder's frames were made from (`frames.json`, written before the first
/// frame): the model file's SHA-256 and every setting that changes a pixel (numeric mode,
/// sample counts, MLP path, the approximation knobs as asked for, the near bound, each frame's
/// camera and size). `--tile-rays` is left out: it changes no pixel.
#[derive(serde::Serialize, serde::Deserialize, PartialEq, Debug)]
pub struct FramesKey {
    model: String,
    model_sha256: String,
    settings_sha256: String,
}

/// The file [`FramesKey`] lives in.
pub const FRAMES_KEY: &str = "frames.json";

impl FramesKey {
    pub fn new(args: &RenderArgs, model: &Model, views: &[View]) -> anyhow::Result<Self> {
        use sha2::Digest as _;
        let bytes = std::fs::read(&args.model)
            .with_context(|| format!("cannot read {}", args.model.display()))?;
        let model_sha256 = nerfpp::train::hex(&sha2::Sha256::digest(&bytes));
        let mut tuning = args.tuning.clone();
        tuning.tile_rays = 0;
        let mut h = sha2::Sha256::new();
        h.update(format!(
            "{tuning:?}|{:?}|{}|{:?}",
            model.config, args.min_depth, args.seconds_per_frame
        ));
        if let Some(t) = args.pixel_interp {
            // Appended only where given, so the keys of folders made before the flag hold.
            h.update(format!("|pixel-interp {t}"));
        }
        h.update(nerfpp::train::dataset_sha256(views));
        Ok(Self {
            model: args.model.display().to_string(),
            model_sha256,
            settings_sha256: nerfpp::train::hex(&h.finalize()),
        })
    }

    /// Whether every frame must be rendered again: `force`, or frames in `dir` from another
    /// key (then only with `force`; without it an error says so). Frames with no record of
    /// what made them are treated as another key's.
    pub fn check(&self, dir: &Path, views: &[View], force: bool) -> anyhow::Result<bool> {
        let path = dir.join(FRAMES_KEY);
        let old: Option<FramesKey> = match std::fs::read_to_string(&path) {
            Ok(t) => Some(
                serde_json::from_str(&t)
                    .with_context(|| format!("{}: not a frames record", path.display()))?,
            ),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => None,
            Err(e) => return Err(e).with_context(|| format!("cannot read {}", path.display())),
        };
        let same = |o: &FramesKey| {
            o.model_sha256 == self.model_sha256 && o.settings_sha256 == self.settings_sha256
        };
        let any_frame = || {
            views
                .iter()
                .any(|v| dir.join(format!("{}.png", v.name)).is_file())
        };
        let why = match &old {
            Some(o) if same(o) => return Ok(force),
            Some(o) if o.model_sha256 != self.model_sha256 => format!(
                "were rendered from another model ({}, SHA-256 {})",
                o.model, o.model_sha256
            ),
            Some(_) => "were rendered with other settings (sample counts, approximations, numeric mode, MLP path, near bound or cameras)".to_string(),
            None if any_frame() => format!("have no record ({FRAMES_KEY}) of the model and settings they came from"),
            None => return Ok(force),
        };
        anyhow::ensure!(
            force,
            "{}: the frames there {why}; pass --force (or --overwrite) to render them again with this model and these settings, or render into another folder",
            dir.display()
        );
        Ok(true)
    }

    pub fn write(&self, dir: &Path) -> anyhow::Result<()> {
        let path = dir.join(FRAMES_KEY);
        nerfpp::io::write_atomic(&path, serde_json::to_string_pretty(self)?.as_bytes())
            .with_context(|| format!("cannot write {}", path.display()))
    }
}
