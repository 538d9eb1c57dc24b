//! The twin of `adam` (glsl/train/adam.comp): torch's Adam step over one tensor.

/// torch.optim.Adam state of one tensor.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct AdamState {
    pub m: Vec<f64>,
    pub v: Vec<f64>,
}

/// One torch Adam step (`step` counts from 1): `m ← β1 m + (1−β1) g`, `v ← β2 v + (1−β2) g²`,
/// `p ← p − lr/(1−β1^t) · m / (√v/√(1−β2^t) + ε)`.
pub fn adam_step(
    p: &mut [f32],
    g: &[f64],
    s: &mut AdamState,
    step: u32,
    lr: f64,
    beta1: f64,
    beta2: f64,
    eps: f64,
) {
    if s.m.len() != p.len() {
        *s = AdamState {
            m: vec![0.0; p.len()],
            v: vec![0.0; p.len()],
        };
    }
    let (bc1, bc2) = (1.0 - beta1.powi(step as i32), 1.0 - beta2.powi(step as i32));
    for i in 0..p.len() {
        s.m[i] = beta1 * s.m[i] + (1.0 - beta1) * g[i];
        s.v[i] = beta2 * s.v[i] + (1.0 - beta2) * g[i] * g[i];
        let denom = s.v[i].sqrt() / bc2.sqrt() + eps;
        p[i] = (p[i] as f64 - lr / bc1 * s.m[i] / denom) as f32;
    }
}
