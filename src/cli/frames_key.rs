//! The key of a render folder's frames (`frames.json`, [`nerfpp::frames_record`]): what the
//! frames are made from, so that a re-run never mixes frames of another model or other settings
//! with the new ones.

use super::RenderArgs;
use nerfpp::frames_record::FramesKey;
use nerfpp::model::Model;
use nerfpp::scene::dataset::View;

/// The key of a job: the model file's SHA-256 (`model_sha256`, of the bytes that were parsed)
/// and that of every setting that changes a pixel (numeric mode, sample counts, MLP path, the
/// approximation knobs as asked for, the near bound, each frame's camera and size).
/// `--tile-rays` is left out: it changes no pixel.
pub fn key(args: &RenderArgs, model: &Model, model_sha256: String, views: &[View]) -> FramesKey {
    use sha2::Digest as _;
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
    FramesKey {
        model: args.model.display().to_string(),
        model_sha256,
        settings_sha256: nerfpp::train::hex(&h.finalize()),
    }
}
