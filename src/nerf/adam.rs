//! The optimiser: one Adam step over the whole parameter arena (the official loop has one Adam
//! per level — the same hyper-parameters and step on disjoint parameters, so one pass is the
//! same), with torch's bias correction.

use crate::abi::render::AdamPush;
use crate::gpu::{Buffer, GpuError, Pipeline, Recorder};

/// Adam hyper-parameters (torch defaults; the official lr is 5e-4).
#[derive(Clone, Copy, Debug)]
pub struct AdamConfig {
    pub lr: f64,
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
}

impl Default for AdamConfig {
    fn default() -> Self {
        Self {
            lr: 5e-4,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
        }
    }
}

/// The arena the step updates: parameters, gradients and both moments, `len` vec4s each.
pub struct AdamArena<'a> {
    pub params: &'a Buffer,
    pub grads: &'a Buffer,
    pub m: &'a Buffer,
    pub v: &'a Buffer,
    pub len: usize,
}

/// Records Adam step number `step` (1-based, as torch counts it).
pub fn record_adam<'a>(
    rec: &mut Recorder<'a>,
    pipe: &'a Pipeline,
    arena: &AdamArena<'a>,
    cfg: &AdamConfig,
    step: u32,
) -> Result<(), GpuError> {
    let t = step as i32;
    let push = AdamPush {
        n: arena.len as u32,
        lr: cfg.lr as f32,
        beta1: cfg.beta1 as f32,
        beta2: cfg.beta2 as f32,
        eps: cfg.eps as f32,
        bias_c1: (1.0 - cfg.beta1.powi(t)) as f32,
        bias_c2: (1.0 - cfg.beta2.powi(t)) as f32,
        pad0: 0,
    };
    rec.dispatch(
        pipe,
        &[
            ("params", arena.params),
            ("grads", arena.grads),
            ("adam_m", arena.m),
            ("adam_v", arena.v),
        ],
        &push,
        pipe.groups(arena.len, 1),
    )
}
