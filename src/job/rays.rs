//! Rays given as JSON rendered through every cascade level, the result in the oracle's key
//! names (`render-rays`): on a device, or by the f64 CPU twin.

use std::path::PathBuf;

use crate::model::Model;
use crate::output::RenderOutput;

use super::tuning::RenderTuning;
use super::JobError;

/// Rays in, every level's results out.
#[derive(Clone, Debug)]
pub struct RaysRender {
    pub model: PathBuf,
    /// The rays (`rays_o`, `rays_d`, `near`/`far` or the bounds the official loader makes).
    pub rays: PathBuf,
    /// The results file (JSON).
    pub out: PathBuf,
    /// Keep every intermediate tensor (samples, weights, densities) in the output.
    pub debug: bool,
    pub tuning: RenderTuning,
}

impl RaysRender {
    /// Renders the rays on `device` (None: the f64 CPU twin), writes the results and returns
    /// them.
    pub fn run(&self, device: Option<&crate::gpu::Context>) -> Result<RenderOutput, JobError> {
        let model = self.tuning.with_samples(Model::load(&self.model)?)?;
        let rays = crate::rays_json::load(&self.rays)?;
        crate::nerf::check_rays(&rays)
            .map_err(|e| JobError::from(e).within(self.rays.display()))?;
        let opts = self.tuning.options(self.debug, &model);
        let mut out = match device {
            None => crate::reference::render::render_mode(&model, &rays, opts.numeric)?,
            Some(ctx) => crate::nerf::Renderer::new(ctx, &model, &opts)?.render(&rays, &opts)?,
        };
        if !self.debug {
            out.strip_debug();
        }
        let text = serde_json::to_string(&out).expect("a JSON value");
        crate::io::write_atomic(&self.out, text.as_bytes()).map_err(JobError::write(&self.out))?;
        Ok(out)
    }
}
