//! Seeded random weights: PyTorch's default `nn.Linear` init, `U(±1/√fan_in)` for weights and
//! biases, from a SplitMix64 stream (used by benchmarks without a model, stated as such).

use super::{Model, ModelConfig};

/// SplitMix64: small, fast, reproducible.
#[derive(Clone, Debug)]
pub struct SplitMix64(pub u64);

impl SplitMix64 {
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [0, 1).
    pub fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }
}

impl Model {
    /// A model of `config` with PyTorch-default random weights from `seed`.
    pub fn random(config: ModelConfig, seed: u64) -> Self {
        let mut model = Model::zeros(config);
        let mut rng = SplitMix64(seed);
        let volumes = model.config.volumes();
        for level in &mut model.levels {
            for &volume in volumes {
                let net = level.net_mut(volume);
                for layer in net.base.iter_mut().chain([
                    &mut net.sigma,
                    &mut net.remap,
                    &mut net.rgb0,
                    &mut net.rgb2,
                ]) {
                    let bound = 1.0 / (layer.n_in as f64).sqrt();
                    for w in layer.weight.iter_mut().chain(layer.bias.iter_mut()) {
                        *w = ((rng.next_f64() * 2.0 - 1.0) * bound) as f32;
                    }
                }
            }
        }
        model.metadata.insert(
            "init".into(),
            format!("random U(±1/sqrt(fan_in)), splitmix64 seed {seed}"),
        );
        model
    }
}
