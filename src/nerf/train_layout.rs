//! Sizes of the per-sample training records (twin of `glsl/lib/train_record.glsl`): activations
//! `[pos P | dir D | h_0..h_{nb-1} (W) | r (256) | z0 (W/2) | σ_pre (1) | rgb (3)]` and gradients
//! `[dpre_0..dpre_{nb-1} (W) | dσ_pre (1) | dr (256) | dz0 (W/2) | dlogits (3)]`.

use crate::abi::render::NetDesc;

pub fn rec_size(n: &NetDesc) -> u32 {
    n.pos_embed_dim + n.dir_embed_dim + n.n_base * n.width + 256 + n.width / 2 + 4
}

pub fn grec_size(n: &NetDesc) -> u32 {
    n.n_base * n.width + 1 + 256 + n.width / 2 + 3
}
