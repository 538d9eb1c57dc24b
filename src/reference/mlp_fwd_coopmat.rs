//! Twin of the cooperative-matrix forward's *shape logic* (glsl/mlp/mlp_fwd_coopmat.comp): the
//! walk over M×N output tiles and K-wide input blocks of one subgroup shape, on the fp16 arena
//! of [`crate::nerf::coopmat::pack`] (weights `[n_out_pad][pitch]`, each input segment padded
//! to K, biases replicated over M rows), with fp16 operands and fp32 sums as the matrices
//! hold them. The arithmetic's readable specification is [`super::mlp_fwd::forward_storage`] with
//! [`super::mlp_fwd::Storage::F16`]; this file answers the other question — whether the tiles,
//! pitches, padding and segment offsets reach every weight once and nothing else — at any shape
//! a driver lists (NVIDIA 16x16x16 and 16x8x16, AMD 16x16x16, Intel 8x16x16, lavapipe 8x8x8),
//! including those no CI device offers. Rows of a matrix product are independent, so one
//! sample's outputs do not depend on the others in its tile; the walk still runs whole tiles of
//! `tile_m` samples (the last one padded by repeating the last sample, as the kernel does).

use super::pack_f16::{to_f16, F16_MAX};
use crate::abi::render::{LayerDesc, NetDesc, MAX_WIDTH};
use crate::nerf::coopmat::{Shape, MAX_DIR_PAD, MAX_POS_PAD};
use half::f16;

/// The kernel's shared-memory pitches (fp16 elements): a few spare columns per row.
const POS_PITCH: usize = MAX_POS_PAD + 8;
const DIR_PITCH: usize = MAX_DIR_PAD + 8;
const H_PITCH: usize = MAX_WIDTH + 8;
const HEAD_PITCH: usize = 16;

/// How a B tile is read from the weight arena: element (k, n) at `n·stride + k`
/// (`ColumnMajor`, the forward's Wᵀ blocks) or at `k·stride + n` (`RowMajor`, the backward's W
/// blocks).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Layout {
    RowMajor,
    ColumnMajor,
}

/// One subgroup multiply-add, `acc (M×N, fp32, row-major) += A (M×K) × B (K×N)`: A row-major
/// from `a[a0..]` with `a_pitch`, B from `b[b0..]` with `b_stride` in `b_layout`. The fp16
/// products are exact in fp32; the sums run over k in order.
#[allow(clippy::too_many_arguments)]
pub fn mma(
    s: Shape,
    acc: &mut [f32],
    a: &[f16],
    a0: usize,
    a_pitch: usize,
    b: &[f16],
    b0: usize,
    b_stride: usize,
    b_layout: Layout,
) {
    let (m, n, k) = (s.m as usize, s.n as usize, s.k as usize);
    for r in 0..m {
        for c in 0..n {
            let mut sum = acc[r * n + c];
            for kk in 0..k {
                let bv = match b_layout {
                    Layout::ColumnMajor => b[b0 + c * b_stride + kk],
                    Layout::RowMajor => b[b0 + kk * b_stride + c],
                };
                sum += a[a0 + r * a_pitch + kk].to_f32() * bv.to_f32();
            }
            acc[r * n + c] = sum;
        }
    }
}

fn pad(n: usize, to: u32) -> usize {
    n.div_ceil(to as usize) * to as usize
}

/// The fp16 arena of one net as the kernel reads it: weights, replicated biases, descriptor.
#[derive(Clone, Copy)]
pub struct Arena<'a> {
    pub w16: &'a [f16],
    pub bias: &'a [f32],
    pub net: &'a NetDesc,
}

/// The shared buffers of one workgroup: encodings and the two hidden buffers (fp16), logits.
struct Tile {
    pos: Vec<f16>,
    dir: Vec<f16>,
    h: [Vec<f16>; 2],
    head: Vec<f32>,
}

/// Which shared buffer an input segment comes from.
#[derive(Clone, Copy)]
enum Src {
    Pos,
    Dir,
    H(usize),
}

impl Tile {
    fn buf(&self, s: Src) -> (&[f16], usize) {
        match s {
            Src::Pos => (&self.pos, POS_PITCH),
            Src::Dir => (&self.dir, DIR_PITCH),
            Src::H(i) => (&self.h[i], H_PITCH),
        }
    }
}

/// A layer's input: (source buffer, padded width) segments in column order.
#[allow(clippy::too_many_arguments)]
fn mac(
    t: &Tile,
    s: Shape,
    l: &LayerDesc,
    w16: &[f16],
    segs: &[(Src, usize)],
    rb: usize,
    cb: usize,
    acc: &mut [f32],
    b_layout: Layout,
) {
    let (m, n, k) = (s.m as usize, s.n as usize, s.k as usize);
    let mut col0 = 0usize;
    for &(src, width) in segs {
        let (buf, pitch) = t.buf(src);
        for kb in 0..width / k {
            let b0 = l.w_off as usize + cb * n * l.n_in as usize + col0 + kb * k;
            mma(
                s,
                acc,
                buf,
                rb * m * pitch + kb * k,
                pitch,
                w16,
                b0,
                l.n_in as usize,
                b_layout,
            );
        }
        col0 += width;
    }
}

fn load_bias(s: Shape, l: &LayerDesc, bias: &[f32], cb: usize) -> Vec<f32> {
    let (m, n) = (s.m as usize, s.n as usize);
    let mut acc = vec![0.0f32; m * n];
    for r in 0..m {
        for c in 0..n {
            acc[r * n + c] = bias[l.b_off as usize + cb * n + r * l.n_out as usize + c];
        }
    }
    acc
}

/// One dense layer into hidden buffer `out` (ReLU or not), every M×N tile of the output.
#[allow(clippy::too_many_arguments)]
fn dense(
    t: &mut Tile,
    s: Shape,
    tile_m: usize,
    a: Arena,
    l: &LayerDesc,
    segs: &[(Src, usize)],
    out: usize,
    relu: bool,
    bl: Layout,
) {
    let (m, n) = (s.m as usize, s.n as usize);
    let (rbs, cbs) = (tile_m / m, l.n_out as usize / n);
    let mut outv = t.h[out].clone();
    for tt in 0..rbs * cbs {
        let (rb, cb) = (tt % rbs, tt / rbs);
        let mut acc = load_bias(s, l, a.bias, cb);
        mac(t, s, l, a.w16, segs, rb, cb, &mut acc, bl);
        for r in 0..m {
            for c in 0..n {
                let v = acc[r * n + c];
                let v = if relu {
                    v.clamp(0.0, F16_MAX)
                } else {
                    v.clamp(-F16_MAX, F16_MAX)
                };
                outv[(rb * m + r) * H_PITCH + cb * n + c] = f16::from_f32(v);
            }
        }
    }
    t.h[out] = outv;
}

/// A head (σ: one output, rgb: three) from hidden buffer `src`: fp32 logits into the head rows.
#[allow(clippy::too_many_arguments)]
fn head(
    t: &mut Tile,
    s: Shape,
    tile_m: usize,
    a: Arena,
    l: &LayerDesc,
    src: usize,
    width: usize,
    bl: Layout,
) {
    let (m, n) = (s.m as usize, s.n as usize);
    for rb in 0..tile_m / m {
        let mut acc = load_bias(s, l, a.bias, 0);
        mac(t, s, l, a.w16, &[(Src::H(src), width)], rb, 0, &mut acc, bl);
        for r in 0..m {
            for c in 0..n {
                t.head[(rb * m + r) * HEAD_PITCH + c] = acc[r * n + c];
            }
        }
    }
}

/// The network's outputs `(rgb, σ)` for every sample (rows of encoded position and view
/// direction, each of the net's real widths), walking tiles of `tile_m` samples at `shape`.
pub fn forward(
    a: Arena,
    shape: Shape,
    tile_m: usize,
    pos: &[Vec<f64>],
    dir: &[Vec<f64>],
) -> Vec<([f32; 3], f32)> {
    forward_reading_b(a, shape, tile_m, pos, dir, Layout::ColumnMajor)
}

/// [`forward`] with the weight blocks read in `b_layout`: `ColumnMajor` is the kernel's walk;
/// `RowMajor` reads every B tile transposed, the mistake a broken kernel makes (the tests'
/// control that the comparison notices one).
pub fn forward_reading_b(
    a: Arena,
    shape: Shape,
    tile_m: usize,
    pos: &[Vec<f64>],
    dir: &[Vec<f64>],
    bl: Layout,
) -> Vec<([f32; 3], f32)> {
    let net = a.net;
    assert!(tile_m % shape.m as usize == 0, "tile_m a multiple of M");
    let (pe, de) = (net.pos_embed_dim as usize, net.dir_embed_dim as usize);
    let (p_pad, d_pad) = (pad(pe, shape.k), pad(de, shape.k));
    assert!(
        p_pad <= MAX_POS_PAD && d_pad <= MAX_DIR_PAD,
        "encodings fit the pitches"
    );
    let (w, nb) = (net.width as usize, net.n_base as usize);
    let mut out = Vec::with_capacity(pos.len());
    for first in (0..pos.len()).step_by(tile_m) {
        let mut t = Tile {
            pos: vec![f16::ZERO; tile_m * POS_PITCH],
            dir: vec![f16::ZERO; tile_m * DIR_PITCH],
            h: [
                vec![f16::ZERO; tile_m * H_PITCH],
                vec![f16::ZERO; tile_m * H_PITCH],
            ],
            head: vec![0.0; tile_m * HEAD_PITCH],
        };
        for s in 0..tile_m {
            let i = (first + s).min(pos.len() - 1);
            for (c, v) in pos[i].iter().enumerate() {
                t.pos[s * POS_PITCH + c] = to_f16(*v as f32);
            }
            for (c, v) in dir[i].iter().enumerate() {
                t.dir[s * DIR_PITCH + c] = f16::from_f32(*v as f32);
            }
        }
        let (mut cur, mut nxt) = (0usize, 1usize);
        dense(
            &mut t,
            shape,
            tile_m,
            a,
            &net.layers[0],
            &[(Src::Pos, p_pad)],
            cur,
            true,
            bl,
        );
        for l in 1..nb {
            let skip = (net.skip_mask >> l) & 1 != 0;
            let segs: Vec<(Src, usize)> = if skip {
                vec![(Src::Pos, p_pad), (Src::H(cur), w)]
            } else {
                vec![(Src::H(cur), w)]
            };
            dense(
                &mut t,
                shape,
                tile_m,
                a,
                &net.layers[l],
                &segs,
                nxt,
                true,
                bl,
            );
            std::mem::swap(&mut cur, &mut nxt);
        }
        head(&mut t, shape, tile_m, a, &net.layers[nb], cur, w, bl);
        let sigma: Vec<f32> = (0..tile_m).map(|s| t.head[s * HEAD_PITCH]).collect();
        dense(
            &mut t,
            shape,
            tile_m,
            a,
            &net.layers[nb + 1],
            &[(Src::H(cur), w)],
            nxt,
            false,
            bl,
        );
        let view = [(Src::H(nxt), MAX_WIDTH), (Src::Dir, d_pad)];
        dense(
            &mut t,
            shape,
            tile_m,
            a,
            &net.layers[nb + 2],
            &view,
            cur,
            true,
            bl,
        );
        head(
            &mut t,
            shape,
            tile_m,
            a,
            &net.layers[nb + 3],
            cur,
            w / 2,
            bl,
        );
        for s in 0..tile_m.min(pos.len() - first) {
            let lg = &t.head[s * HEAD_PITCH..s * HEAD_PITCH + 3];
            let sig = |x: f32| 1.0 / (1.0 + (-x).exp());
            out.push(([sig(lg[0]), sig(lg[1]), sig(lg[2])], sigma[s].abs()));
        }
    }
    out
}
