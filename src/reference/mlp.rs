//! The official `MLPNet.forward` for one sample: ReLU base layers with the encoded position
//! concatenated in front before the layer after each skip, `σ = |sigma_layer(h)|`,
//! `r = remap(h)` (256 wide, no activation), `rgb = sigmoid(rgb2(ReLU(rgb0([r, dir_embed]))))`.

use crate::model::{Linear, MlpNet, ModelConfig};

fn dense(layer: &Linear, x: &[f64], relu: bool) -> Vec<f64> {
    assert_eq!(x.len(), layer.n_in, "layer input width");
    (0..layer.n_out)
        .map(|o| {
            let row = &layer.weight[o * layer.n_in..(o + 1) * layer.n_in];
            let y =
                layer.bias[o] as f64 + row.iter().zip(x).map(|(w, v)| *w as f64 * v).sum::<f64>();
            if relu {
                y.max(0.0)
            } else {
                y
            }
        })
        .collect()
}

/// Raw network outputs of one sample: `(rgb, sigma)`.
pub fn forward(
    net: &MlpNet,
    cfg: &ModelConfig,
    pos_embed: &[f64],
    dir_embed: &[f64],
) -> ([f64; 3], f64) {
    let mut h = dense(&net.base[0], pos_embed, true);
    for l in 1..net.base.len() {
        if cfg.skip_before(l) {
            let mut cat = pos_embed.to_vec();
            cat.extend_from_slice(&h);
            h = cat;
        }
        h = dense(&net.base[l], &h, true);
    }
    let sigma = dense(&net.sigma, &h, false)[0].abs();
    let mut r = dense(&net.remap, &h, false);
    r.extend_from_slice(dir_embed);
    let hidden = dense(&net.rgb0, &r, true);
    let logits = dense(&net.rgb2, &hidden, false);
    let sig = |x: f64| 1.0 / (1.0 + (-x).exp());
    ([sig(logits[0]), sig(logits[1]), sig(logits[2])], sigma)
}
