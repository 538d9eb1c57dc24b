//! Twin of the occupancy grids' σ source: the density the grid build reads at its probe points
//! (`nerf::occupancy::Occupancy::build`), from the f64 MLP twin with the official arithmetic —
//! the reference for the GPU evaluator (`nerf::Renderer::occupancy`).

use super::mlp_fwd;
use crate::model::{Model, Volume};
use crate::nerf::occupancy::SigmaSource;

/// The f64 twin's σ (official arithmetic) — the reference for the GPU evaluator.
pub fn twin_sigma(model: &Model) -> impl SigmaSource<Error = std::convert::Infallible> + '_ {
    struct Twin<'m>(&'m Model);
    impl SigmaSource for Twin<'_> {
        type Error = std::convert::Infallible;
        fn has_background(&self) -> bool {
            self.0.config.background.is_nerf()
        }
        fn sigma(
            &mut self,
            level: usize,
            volume: Volume,
            points: &[[f32; 4]],
        ) -> Result<Vec<f32>, Self::Error> {
            let (model, cfg) = (self.0, &self.0.config);
            let de = mlp_fwd::embed(&[0.0, 0.0, 1.0], cfg.max_freq_log2_viewdirs);
            let (net, dim) = match volume {
                Volume::Fg => (&model.levels[level].fg, 3),
                Volume::Bg => (&model.levels[level].bg, 4),
            };
            Ok(points
                .iter()
                .map(|p| {
                    let pos: Vec<f64> = p[..dim].iter().map(|&v| v as f64).collect();
                    let pe = mlp_fwd::embed(&pos, cfg.max_freq_log2);
                    debug_assert_eq!(pe.len(), cfg.pos_embed_dim(volume));
                    mlp_fwd::forward(net, cfg, &pe, &de).1 as f32
                })
                .collect())
        }
    }
    Twin(model)
}
