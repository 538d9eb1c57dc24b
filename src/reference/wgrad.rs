//! The twin of the weight-gradient stage — `wgrad` (glsl/mlp/wgrad.comp, fp32),
//! `wgrad_coopmat` (its cooperative-matrix form) and `wgrad_reduce` (the sum of their
//! per-chunk partial sums): every layer's `∂L/∂W = Σ_samples dy ⊗ x` and `∂L/∂b = Σ dy`, from
//! the layer's input `x` and the gradient `dy` of its pre-activation that `mlp_bwd` leaves.

use crate::model::MlpNet;

/// Gradients of one `nn.Linear`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LinearGrad {
    pub d_weight: Vec<f64>,
    pub d_bias: Vec<f64>,
}

/// Gradients of one `MLPNet`, in the order of [`MlpNet::layers`].
#[derive(Clone, Debug, Default, PartialEq)]
pub struct MlpGrad {
    pub layers: Vec<LinearGrad>,
}

impl MlpGrad {
    pub fn zeros(net: &MlpNet) -> Self {
        Self {
            layers: net
                .layers()
                .iter()
                .map(|l| LinearGrad {
                    d_weight: vec![0.0; l.weight.len()],
                    d_bias: vec![0.0; l.bias.len()],
                })
                .collect(),
        }
    }
}

/// Adds one sample's `dy ⊗ x` and `dy` to the layer's gradients `g` (a zero `dy` adds
/// nothing).
pub fn accumulate(g: &mut LinearGrad, x: &[f64], dy: &[f64]) {
    let n_in = x.len();
    for (o, &dy) in dy.iter().enumerate() {
        if dy == 0.0 {
            continue;
        }
        g.d_bias[o] += dy;
        for (i, &x) in x.iter().enumerate() {
            g.d_weight[o * n_in + i] += dy * x;
        }
    }
}
