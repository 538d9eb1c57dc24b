//! The parameter arena: every layer of every net (level × volume) in one contiguous buffer,
//! described by one [`NetDesc`] per net (`index = level·2 + volume`). Layout, in vec4 units:
//! a layer's weights are blocks of four outputs, `W4[ob][i] = (W[4ob][i], …, W[4ob+3][i])`
//! (`ob < ⌈n_out/4⌉`, missing outputs zero), then its bias in the same blocks. One uniform vec4
//! load thus feeds four output neurons in the fused kernel.

use crate::abi::render::{
    LayerDesc, NetDesc, MAX_DIR_EMBED, MAX_LAYERS, MAX_POS_EMBED, MAX_SAMPLES, MAX_WIDTH,
};
use crate::model::{Model, Volume, REMAP_WIDTH};

/// Why a model cannot run on the fused kernels.
#[derive(Debug, thiserror::Error)]
#[error("the fused kernels hold at most {what} = {max}; this model needs {found}")]
pub struct Unsupported {
    pub what: &'static str,
    pub max: usize,
    pub found: usize,
}

pub fn net_index(level: usize, volume: Volume) -> usize {
    level * 2 + if volume == Volume::Fg { 0 } else { 1 }
}

/// The net descriptors of `model` without layer offsets (shape, encodings, skips), after
/// checking that the fused kernels can hold it; indexed by [`net_index`]. Both arenas (this
/// module's fp32 one and [`crate::nerf::coopmat`]'s fp16 one) fill in the layers.
pub fn descriptors(model: &Model) -> Result<Vec<NetDesc>, Unsupported> {
    let cfg = &model.config;
    let check = |what, max: usize, found: usize| {
        if found > max {
            Err(Unsupported { what, max, found })
        } else {
            Ok(())
        }
    };
    check("hidden width", MAX_WIDTH, cfg.netwidth)?;
    check(
        "encoded position width",
        MAX_POS_EMBED,
        cfg.pos_embed_dim(Volume::Bg),
    )?;
    check(
        "encoded direction width",
        MAX_DIR_EMBED,
        cfg.dir_embed_dim(),
    )?;
    check("layers per net", MAX_LAYERS, cfg.netdepth + 4)?;
    check(
        "samples per ray",
        MAX_SAMPLES,
        cfg.samples_at(cfg.cascade_samples.len() - 1),
    )?;
    check("remap width", MAX_WIDTH, REMAP_WIDTH)?;
    let mut nets = vec![NetDesc::default(); model.levels.len() * 2];
    for m in 0..model.levels.len() {
        for volume in Volume::ALL {
            nets[net_index(m, volume)] = NetDesc {
                n_base: cfg.netdepth as u32,
                width: cfg.netwidth as u32,
                pos_freqs: cfg.max_freq_log2 as u32,
                dir_freqs: cfg.max_freq_log2_viewdirs as u32,
                skip_mask: (1..cfg.netdepth)
                    .filter(|&l| cfg.skip_before(l))
                    .fold(0u32, |acc, l| acc | (1 << l)),
                pos_dim: volume.input_dim() as u32,
                pos_embed_dim: cfg.pos_embed_dim(volume) as u32,
                dir_embed_dim: cfg.dir_embed_dim() as u32,
                ..Default::default()
            };
        }
    }
    Ok(nets)
}

/// Packs `model` into the arena and its net descriptors.
pub fn pack(model: &Model) -> Result<(Vec<[f32; 4]>, Vec<NetDesc>), Unsupported> {
    let mut nets = descriptors(model)?;
    let mut arena: Vec<[f32; 4]> = Vec::with_capacity(model.n_params() / 4 + 64);
    for (m, level) in model.levels.iter().enumerate() {
        for volume in Volume::ALL {
            let net = level.net(volume);
            let desc = &mut nets[net_index(m, volume)];
            for (slot, layer) in desc.layers.iter_mut().zip(net.layers()) {
                let blocks = layer.n_out.div_ceil(4);
                let w_off = arena.len() as u32;
                for ob in 0..blocks {
                    for i in 0..layer.n_in {
                        let mut v = [0f32; 4];
                        for (j, vj) in v.iter_mut().enumerate() {
                            let o = 4 * ob + j;
                            if o < layer.n_out {
                                *vj = layer.weight[o * layer.n_in + i];
                            }
                        }
                        arena.push(v);
                    }
                }
                let b_off = arena.len() as u32;
                for ob in 0..blocks {
                    let mut v = [0f32; 4];
                    for (j, vj) in v.iter_mut().enumerate() {
                        if 4 * ob + j < layer.n_out {
                            *vj = layer.bias[4 * ob + j];
                        }
                    }
                    arena.push(v);
                }
                *slot = LayerDesc {
                    w_off,
                    b_off,
                    n_in: layer.n_in as u32,
                    n_out: layer.n_out as u32,
                };
            }
        }
    }
    Ok((arena, nets))
}

/// The inverse of [`pack`]: the tensors of `template`'s architecture read back from an arena
/// (parameters, or gradients in the same layout).
pub fn unpack(template: &Model, arena: &[[f32; 4]], nets: &[NetDesc]) -> Model {
    let mut out = template.clone();
    for (m, level) in out.levels.iter_mut().enumerate() {
        for volume in Volume::ALL {
            let desc = &nets[net_index(m, volume)];
            let net = match volume {
                Volume::Fg => &mut level.fg,
                Volume::Bg => &mut level.bg,
            };
            let mut layers: Vec<&mut crate::model::Linear> = net.base.iter_mut().collect();
            layers.extend([&mut net.sigma, &mut net.remap, &mut net.rgb0, &mut net.rgb2]);
            for (layer, d) in layers.into_iter().zip(desc.layers.iter()) {
                for o in 0..layer.n_out {
                    for i in 0..layer.n_in {
                        layer.weight[o * layer.n_in + i] =
                            arena[d.w_off as usize + (o / 4) * layer.n_in + i][o % 4];
                    }
                    layer.bias[o] = arena[d.b_off as usize + o / 4][o % 4];
                }
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::{net_index, pack};
    use crate::model::{Background, Model, ModelConfig};

    /// The multiply-adds a training step is sized and a preset picked by
    /// (`ModelConfig::train_macs_per_ray`) are the packed nets' weights, three times over.
    #[test]
    fn train_macs_per_ray_counts_the_packed_weights() {
        let mut bounded = ModelConfig::tiny();
        bounded.background = Background::Colour([1.0; 3]);
        for cfg in [
            ModelConfig::tiny(),
            ModelConfig::small(),
            ModelConfig::paper(),
            bounded,
        ] {
            let (_, nets) = pack(&Model::random(cfg.clone(), 1)).expect("pack");
            let counted: usize = (0..cfg.cascade_samples.len())
                .map(|m| {
                    let per_sample: usize = cfg
                        .volumes()
                        .iter()
                        .map(|&v| {
                            let d = &nets[net_index(m, v)];
                            d.layers[..d.n_base as usize + 4]
                                .iter()
                                .map(|l| l.n_in as usize * l.n_out as usize)
                                .sum::<usize>()
                        })
                        .sum();
                    3 * per_sample * cfg.samples_at(m)
                })
                .sum();
            assert_eq!(cfg.train_macs_per_ray(), counted, "{cfg:?}");
        }
    }
}
