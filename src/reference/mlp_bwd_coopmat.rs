//! Twin of the cooperative-matrix backward's *shape logic* (glsl/mlp/mlp_bwd_coopmat.comp):
//! per layer, the entering gradient dy of a tile of samples is held as fp16 rows, each row
//! scaled by the power of two that maps its largest |value| to [2^13, 2^14), and
//! `dx = dy · W` comes from M×N tiles of A = dy (K-wide blocks over the layer's padded outputs)
//! and B = K rows of the fp16 weight arena read row-major; the scale is divided out before the
//! ReLU mask. The arithmetic's readable specification is [`super::backward`] (f64); this file
//! checks the tiles, the padding of the outputs (a multiple of both N and K) and the fp16 row
//! scaling at any shape a driver lists. Rows are independent, as in the forward.

use super::mlp_fwd_coopmat::{mma, Arena, Layout};
use super::pack_f16::to_f16;
use crate::abi::render::MAX_WIDTH;
use crate::nerf::coopmat::Shape;
use half::f16;

const DY_PITCH: usize = MAX_WIDTH + 8;
const DX_PITCH: usize = MAX_WIDTH + 4;

/// What the gradient pass reads of one sample's forward: each base layer's output (after its
/// ReLU), σ's pre-activation, the view branch's hidden output (after its ReLU) and the colour.
#[derive(Clone, Debug)]
pub struct SampleActs {
    pub base_h: Vec<Vec<f64>>,
    pub sigma_pre: f64,
    pub z0: Vec<f64>,
    pub rgb: [f64; 3],
}

/// `lib/fp16.glsl` `f16_row_scale`: 2^(13 − ⌊log2 mx⌋), 1 for a zero or non-finite row.
pub fn row_scale(mx: f32) -> f32 {
    if mx > 0.0 && mx < 3.0e38 {
        (13.0 - mx.log2().floor()).exp2()
    } else {
        1.0
    }
}

struct Tile {
    dx: Vec<f32>,
    dy: Vec<f16>,
    scale: Vec<f32>,
}

/// `set_dy`: the scale divided out of dx, the ReLU mask, the gradient written to `grads` (layer
/// `layer`), then fp16 dy rows rescaled (or not, with `scale_rows` false), zero up to `k_pad`.
#[allow(clippy::too_many_arguments)]
fn set_dy(
    t: &mut Tile,
    first: usize,
    n: usize,
    mask: impl Fn(usize, usize) -> bool,
    layer: usize,
    k_pad: usize,
    scale_rows: bool,
    grads: &mut [Vec<Vec<f32>>],
) {
    for (s, sc) in t.scale.iter_mut().enumerate() {
        let mut m = 0.0f32;
        for k in 0..n {
            let mut g = t.dx[s * DX_PITCH + k] / *sc;
            if !mask(s, k) {
                g = 0.0;
            }
            if let Some(out) = grads.get_mut(first + s) {
                out[layer][k] = g;
            }
            t.dx[s * DX_PITCH + k] = g;
            m = m.max(g.abs());
        }
        *sc = if scale_rows { row_scale(m) } else { 1.0 };
        for k in 0..k_pad {
            let g = if k < n {
                t.dx[s * DX_PITCH + k] * *sc
            } else {
                0.0
            };
            t.dy[s * DY_PITCH + k] = to_f16(g);
        }
    }
}

/// `back`: dx[s][c] = Σ_o dy[s][o]·W[o][col0 + c] for c < n_cols, over K-blocks of the
/// layer's padded outputs.
fn back(t: &mut Tile, s: Shape, tile_m: usize, a: Arena, layer: usize, col0: usize, n_cols: usize) {
    let l = &a.net.layers[layer];
    let (m, n, k) = (s.m as usize, s.n as usize, s.k as usize);
    let (rbs, cbs) = (tile_m / m, n_cols / n);
    for tt in 0..rbs * cbs {
        let (rb, cb) = (tt % rbs, tt / rbs);
        let mut acc = vec![0.0f32; m * n];
        for kb in 0..l.n_out as usize / k {
            let b0 = l.w_off as usize + kb * k * l.n_in as usize + col0 + cb * n;
            mma(
                s,
                &mut acc,
                &t.dy,
                rb * m * DY_PITCH + kb * k,
                DY_PITCH,
                a.w16,
                b0,
                l.n_in as usize,
                Layout::RowMajor,
            );
        }
        for r in 0..m {
            for c in 0..n {
                t.dx[(rb * m + r) * DX_PITCH + cb * n + c] = acc[r * n + c];
            }
        }
    }
}

/// The gradient with respect to every layer's pre-activation (in the order of
/// [`crate::model::MlpNet::layers`]: base layers, σ, remap, rgb0, rgb2), per sample, from the
/// upstream `(∂rgb, ∂σ)`, walking tiles of `tile_m` samples at `shape`. `scale_rows` false
/// leaves dy unscaled (what the kernel would do without its fp16 range handling).
pub fn backward(
    a: Arena,
    shape: Shape,
    tile_m: usize,
    acts: &[SampleActs],
    d_raw: &[[f64; 4]],
    scale_rows: bool,
) -> Vec<Vec<Vec<f32>>> {
    let net = a.net;
    assert!(tile_m % shape.m as usize == 0, "tile_m a multiple of M");
    let (w, nb) = (net.width as usize, net.n_base as usize);
    let widths: Vec<usize> = (0..nb).map(|_| w).chain([1, MAX_WIDTH, w / 2, 3]).collect();
    let mut grads: Vec<Vec<Vec<f32>>> = acts
        .iter()
        .map(|_| widths.iter().map(|&n| vec![0.0; n]).collect())
        .collect();
    let p_pad = (net.pos_embed_dim as usize).div_ceil(shape.k as usize) * shape.k as usize;
    for first in (0..acts.len()).step_by(tile_m) {
        let at = |s: usize| (first + s).min(acts.len() - 1);
        let mut t = Tile {
            dx: vec![0.0; tile_m * DX_PITCH],
            dy: vec![f16::ZERO; tile_m * DY_PITCH],
            scale: vec![1.0; tile_m],
        };
        for s in 0..tile_m {
            let (c, d) = (acts[at(s)].rgb, d_raw[at(s)]);
            for k in 0..3 {
                t.dx[s * DX_PITCH + k] = d[k] as f32 * c[k] as f32 * (1.0 - c[k] as f32);
            }
        }
        let lay = |i: usize| net.layers[i].n_out as usize;
        let g = &mut grads[..];
        set_dy(
            &mut t,
            first,
            3,
            |_, _| true,
            nb + 3,
            lay(nb + 3),
            scale_rows,
            g,
        );
        back(&mut t, shape, tile_m, a, nb + 3, 0, w / 2);
        let z0 = |s: usize, k: usize| acts[at(s)].z0[k] > 0.0;
        set_dy(&mut t, first, w / 2, z0, nb + 2, lay(nb + 2), scale_rows, g);
        back(&mut t, shape, tile_m, a, nb + 2, 0, MAX_WIDTH);
        set_dy(
            &mut t,
            first,
            MAX_WIDTH,
            |_, _| true,
            nb + 1,
            lay(nb + 1),
            scale_rows,
            g,
        );
        back(&mut t, shape, tile_m, a, nb + 1, 0, w);
        // σ = |s|: the rank-1 update of dx by the σ row of the arena, in dx's scale.
        let ls = &net.layers[nb];
        for s in 0..tile_m {
            let (sp, dsig) = (acts[at(s)].sigma_pre, d_raw[at(s)][3] as f32);
            let ds = dsig
                * if sp > 0.0 {
                    1.0
                } else if sp < 0.0 {
                    -1.0
                } else {
                    0.0
                };
            if let Some(out) = g.get_mut(first + s) {
                out[nb][0] = ds;
            }
            for k in 0..w {
                t.dx[s * DX_PITCH + k] += a.w16[ls.w_off as usize + k].to_f32() * ds * t.scale[s];
            }
        }
        for li in (0..nb).rev() {
            let h = |s: usize, k: usize| acts[at(s)].base_h[li][k] > 0.0;
            set_dy(&mut t, first, w, h, li, lay(li), scale_rows, g);
            if li == 0 {
                break;
            }
            let skip = (net.skip_mask >> li) & 1 != 0;
            back(
                &mut t,
                shape,
                tile_m,
                a,
                li,
                if skip { p_pad } else { 0 },
                w,
            );
        }
    }
    grads
}
