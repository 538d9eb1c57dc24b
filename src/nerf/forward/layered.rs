//! The layered MLP for CPU drivers whose code generator keeps straight-line code straight
//! (Mesa ≥ 26 llvmpipe; docs/PERFORMANCE.md, "The layered MLP"): per slice of samples,
//! `mlp_fwd_encode_*` (encoding) → one `mlp_fwd_layer` dispatch per dense layer → `mlp_fwd_head` (σ, rgb),
//! the activations feature-major in a scratch buffer of tiles. Each layer's input widths are
//! specialisation constants, so llvmpipe unrolls the kernel into one straight block: no loop,
//! no execution mask, no bounds check. The arithmetic is the fused kernel's, in its order, so
//! the raw outputs are bit-identical to `mlp_fwd_*` (tests/layered_mlp.rs).

use std::collections::BTreeMap;

use crate::abi::layer::{
    DispatchArgsSlicesPush, MlpFwdEncodePush, MlpFwdHeadPush, MlpFwdLayerPush, MAX_SLICE_ARGS,
};
use crate::abi::render::{MlpFwdPush, NetDesc};
use crate::gpu::{Buffer, Context, GpuError, Memory, Pipeline, Recorder};
use crate::kernels::k;
use crate::model::{NumericMode, REMAP_WIDTH};

/// Tiles of 64 samples one slice holds: the scratch buffer is `SLICE_TILES · 64 · rows`
/// floats (41 MiB at the paper's width).
pub const SLICE_TILES: u32 = 256;
/// Most output blocks of four one invocation of `mlp_fwd_layer` holds (16 outputs; 2026-12-25 on
/// Mesa 26.2: 38–59 GFLOP/s at 256 x 256 against 12–43 at 8 outputs, and 4x the compile time
/// at 32 for at most 1.3x).
const MAX_BLOCKS: u32 = 4;

/// The specialisation constants of one `mlp_fwd_layer` pipeline.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
struct LayerSpec {
    n0: u32,
    n1: u32,
    blocks: u32,
    relu: bool,
}

/// One dense layer of one net: its pipeline's constants, its push constants and the grid's x;
/// `pipe` and `slot` (set by [`LayeredMlp::new`]) index its pipeline and its grid width.
#[derive(Clone, Copy, Debug)]
struct Step {
    spec: LayerSpec,
    push: MlpFwdLayerPush,
    gx: u32,
    pipe: usize,
    slot: u32,
}

/// The rows of a tile: encoded position at 0, then the direction, two hidden buffers, σ, rgb.
#[derive(Clone, Copy, Debug)]
struct Rows {
    dir: u32,
    h: [u32; 2],
    sigma: u32,
    rgb: u32,
    total: u32,
}

impl Rows {
    fn of(nets: &[NetDesc]) -> Rows {
        let pos = nets.iter().map(|n| n.pos_embed_dim).max().unwrap_or(0);
        let dir_w = nets.iter().map(|n| n.dir_embed_dim).max().unwrap_or(0);
        let width = nets.iter().map(|n| n.width).max().unwrap_or(0);
        // Every layer writes whole groups of 4·MAX_BLOCKS outputs.
        let h = width
            .max(REMAP_WIDTH as u32)
            .next_multiple_of(4 * MAX_BLOCKS);
        let h0 = pos + dir_w;
        Rows {
            dir: pos,
            h: [h0, h0 + h],
            sigma: h0 + 2 * h,
            rgb: h0 + 2 * h + 4,
            total: h0 + 2 * h + 8,
        }
    }
}

/// One net's layers: the σ part (base layers and σ head) and the colour branch after it.
#[derive(Debug)]
struct NetSteps {
    sigma: Vec<Step>,
    colour: Vec<Step>,
}

fn step(
    net: &NetDesc,
    l: usize,
    (in0, n0): (u32, u32),
    (in1, n1): (u32, u32),
    out_row: u32,
    relu: bool,
) -> Result<Step, GpuError> {
    let d = net.layers[l];
    if d.n_in != n0 + n1 || d.n_out == 0 {
        return Err(GpuError::Layout {
            kernel: k::MLP_FWD_LAYER.name.into(),
            reason: format!(
                "layer {l} has {} inputs and {} outputs; its segments give {}",
                d.n_in,
                d.n_out,
                n0 + n1
            ),
        });
    }
    let blocks = d.n_out.div_ceil(4).min(MAX_BLOCKS);
    Ok(Step {
        spec: LayerSpec {
            n0,
            n1,
            blocks,
            relu,
        },
        push: MlpFwdLayerPush {
            w_off: d.w_off,
            b_off: d.b_off,
            n_in: d.n_in,
            n_out: d.n_out,
            in0_row: in0,
            in1_row: in1,
            out_row,
            ..Default::default()
        },
        gx: d.n_out.div_ceil(4).div_ceil(blocks),
        pipe: 0,
        slot: 0,
    })
}

/// The steps of `net` in the fused kernel's order (glsl/mlp/mlp_fwd.comp), ping-ponging between
/// the two hidden buffers.
fn net_steps(net: &NetDesc, rows: &Rows) -> Result<NetSteps, GpuError> {
    let (pos, dir) = ((0, net.pos_embed_dim), (rows.dir, net.dir_embed_dim));
    let none = (0, 0);
    let (w, nb) = (net.width, net.n_base as usize);
    let [mut cur, mut nxt] = rows.h;
    let mut sigma = vec![step(net, 0, pos, none, cur, true)?];
    for l in 1..nb {
        let s = if (net.skip_mask >> l) & 1 != 0 {
            step(net, l, pos, (cur, w), nxt, true)?
        } else {
            step(net, l, (cur, w), none, nxt, true)?
        };
        sigma.push(s);
        std::mem::swap(&mut cur, &mut nxt);
    }
    sigma.push(step(net, nb, (cur, w), none, rows.sigma, false)?);
    let remap = REMAP_WIDTH as u32;
    let colour = vec![
        step(net, nb + 1, (cur, w), none, nxt, false)?,
        step(net, nb + 2, (nxt, remap), dir, cur, true)?,
        step(net, nb + 3, (cur, w / 2), none, rows.rgb, false)?,
    ];
    Ok(NetSteps { sigma, colour })
}

/// Where a compacted dispatch's list, counts and indirect grids are.
pub(crate) struct Compacted<'a> {
    pub live: &'a Buffer,
    pub stats: &'a Buffer,
    /// Index into `stats` the list's length is added to.
    pub stat: u32,
}

/// The layered MLP of one model: its pipelines, per-net steps and scratch buffers.
pub struct LayeredMlp {
    encode: [Pipeline; 2],
    head: Pipeline,
    slice_args: Pipeline,
    /// One `mlp_fwd_layer` pipeline per distinct [`LayerSpec`] ([`Step::pipe`]).
    layers: Vec<Pipeline>,
    nets: Vec<NetSteps>,
    rows: Rows,
    /// The distinct grid x extents of the dispatches (1 first, slot 0: encoding and head),
    /// padded with zeros to `dispatch_args_slices`'s eight.
    gx: [u32; 8],
    n_gx: u32,
    x: Buffer,
    args: Buffer,
}

impl LayeredMlp {
    /// The layered MLP of the nets `nets` (the arena's descriptors, [`crate::nerf::params`]).
    pub fn new(ctx: &Context, nets: &[NetDesc], numeric: NumericMode) -> Result<Self, GpuError> {
        let rows = Rows::of(nets);
        let mut steps = nets
            .iter()
            .map(|n| net_steps(n, &rows))
            .collect::<Result<Vec<_>, _>>()?;
        let mut specs: BTreeMap<LayerSpec, usize> = BTreeMap::new();
        let mut layers = Vec::new();
        let mut gx = vec![1];
        for s in steps
            .iter_mut()
            .flat_map(|n| n.sigma.iter_mut().chain(&mut n.colour))
        {
            s.pipe = match specs.get(&s.spec) {
                Some(&i) => i,
                None => {
                    let spec = [
                        ("N0", s.spec.n0),
                        ("N1", s.spec.n1),
                        ("BLOCKS", s.spec.blocks),
                        ("RELU", u32::from(s.spec.relu)),
                    ];
                    layers.push(Pipeline::new(ctx, k::MLP_FWD_LAYER, &spec)?);
                    specs.insert(s.spec, layers.len() - 1);
                    layers.len() - 1
                }
            };
            s.slot = match gx.iter().position(|&x| x == s.gx) {
                Some(i) => i as u32,
                None => {
                    gx.push(s.gx);
                    gx.len() as u32 - 1
                }
            };
        }
        let mut gx8 = [0u32; 8];
        if gx.len() > gx8.len() {
            return Err(GpuError::Layout {
                kernel: k::DISPATCH_ARGS_SLICES.name.into(),
                reason: format!("{} distinct grid widths, at most 8", gx.len()),
            });
        }
        gx8[..gx.len()].copy_from_slice(&gx);
        let tile = k::MLP_FWD_LAYER.local_size[0];
        let floats = (SLICE_TILES * tile * rows.total) as u64;
        let robust = [numeric.spec()];
        Ok(Self {
            encode: [
                Pipeline::new(ctx, k::MLP_FWD_ENCODE_FG, &robust)?,
                Pipeline::new(ctx, k::MLP_FWD_ENCODE_BG, &robust)?,
            ],
            head: Pipeline::new(ctx, k::MLP_FWD_HEAD, &[])?,
            slice_args: Pipeline::new(ctx, k::DISPATCH_ARGS_SLICES, &[])?,
            layers,
            nets: steps,
            rows,
            gx: gx8,
            n_gx: gx.len() as u32,
            x: Buffer::new(ctx, "layered.x", floats * 4, Memory::Device)?,
            args: Buffer::new(
                ctx,
                "layered.args",
                (MAX_SLICE_ARGS * 12) as u64,
                Memory::Device,
            )?,
        })
    }

    /// Samples one slice holds.
    fn slice(&self) -> u32 {
        SLICE_TILES * k::MLP_FWD_LAYER.local_size[0]
    }

    /// Records the MLP of `fwd.net` over `fwd.n_samples` samples (or, `compacted`, over the
    /// list `live` the device wrote, at most that many), reading `rays` and `z` and writing
    /// `raw` as `mlp_fwd_*` does; `v`: 0 fg, 1 bg.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn record<'a>(
        &'a self,
        rec: &mut Recorder<'a>,
        params: &'a Buffer,
        nets: &'a Buffer,
        [rays, z, raw]: [&'a Buffer; 3],
        v: usize,
        fwd: &MlpFwdPush,
        compacted: Option<Compacted<'a>>,
    ) -> Result<(), GpuError> {
        let net = self
            .nets
            .get(fwd.net as usize)
            .ok_or_else(|| GpuError::Layout {
                kernel: k::MLP_FWD_LAYER.name.into(),
                reason: format!("net {} of {}", fwd.net, self.nets.len()),
            })?;
        let steps: Vec<&Step> = if fwd.colour != 0 {
            net.sigma.iter().chain(&net.colour).collect()
        } else {
            net.sigma.iter().collect()
        };
        let slice = self.slice();
        let n_slices = fwd.n_samples.max(1).div_ceil(slice);
        let live = compacted.as_ref().map_or(z, |c| c.live);
        let n_gx = self.n_gx;
        let batch = (MAX_SLICE_ARGS as u32 / n_gx).max(1);
        let compacted_flag = u32::from(compacted.is_some());
        let mut ep = MlpFwdEncodePush {
            n_samples: fwd.n_samples,
            samples_per_ray: fwd.samples_per_ray,
            net: fwd.net,
            rows: self.rows.total,
            compacted: compacted_flag,
            dir_row: self.rows.dir,
            ..Default::default()
        };
        let mut hp = MlpFwdHeadPush {
            n_samples: fwd.n_samples,
            rows: self.rows.total,
            compacted: compacted_flag,
            colour: fwd.colour,
            sig_row: self.rows.sigma,
            rgb_row: self.rows.rgb,
            ..Default::default()
        };
        for s in 0..n_slices {
            let first = s * slice;
            ep.first = first;
            hp.first = first;
            // This slice's grid of the dispatch extent in `slot`.
            let grid = |slot: u32| -> Grid {
                match &compacted {
                    None => {
                        let tiles = (fwd.n_samples - first).div_ceil(64).min(SLICE_TILES);
                        Grid::Direct([self.gx[slot as usize], tiles, 1])
                    }
                    Some(_) => Grid::At(((s % batch) * n_gx + slot) as u64 * 12),
                }
            };
            if let (Some(c), 0) = (&compacted, s % batch) {
                let n = batch.min(n_slices - s);
                let gxs = self.gx;
                let ap = DispatchArgsSlicesPush {
                    slice0: s,
                    n_slices: n,
                    slice_tiles: SLICE_TILES,
                    n_gx,
                    stat: c.stat,
                    gx0: [gxs[0], gxs[1], gxs[2], gxs[3]],
                    gx1: [gxs[4], gxs[5], gxs[6], gxs[7]],
                    ..Default::default()
                };
                let bind = [("live", c.live), ("args", &self.args), ("stats", c.stats)];
                let groups = self.slice_args.groups((n * n_gx) as usize, 1);
                rec.dispatch(&self.slice_args, &bind, &ap, groups)?;
            }
            let enc = &self.encode[v];
            let bind = [
                ("rays", rays),
                ("z", z),
                ("nets", nets),
                ("live", live),
                ("x", &self.x),
            ];
            self.dispatch(rec, enc, &bind, &ep, grid(0))?;
            for st in &steps {
                let pipe = &self.layers[st.pipe];
                let push = MlpFwdLayerPush {
                    rows: self.rows.total,
                    ..st.push
                };
                self.dispatch(
                    rec,
                    pipe,
                    &[("params", params), ("x", &self.x)],
                    &push,
                    grid(st.slot),
                )?;
            }
            let bind = [("x", &self.x), ("live", live), ("raw", raw)];
            self.dispatch(rec, &self.head, &bind, &hp, grid(0))?;
        }
        Ok(())
    }

    fn dispatch<'a, P: crate::abi::PushConstants>(
        &'a self,
        rec: &mut Recorder<'a>,
        pipe: &'a Pipeline,
        bind: &[(&str, &'a Buffer)],
        push: &P,
        grid: Grid,
    ) -> Result<(), GpuError> {
        match grid {
            Grid::Direct(g) => rec.dispatch(pipe, bind, push, g),
            Grid::At(offset) => rec.dispatch_indirect_at(pipe, bind, push, &self.args, offset),
        }
    }

    /// Outputs one invocation of `mlp_fwd_layer` computes (its widest layer's).
    pub fn outputs_per_invocation(&self) -> u32 {
        self.steps().map(|s| 4 * s.spec.blocks).max().unwrap_or(0)
    }

    /// The widest input of a layer: every one of its multiply-adds is one straight line.
    pub fn widest_input(&self) -> u32 {
        self.steps()
            .map(|s| s.spec.n0 + s.spec.n1)
            .max()
            .unwrap_or(0)
    }

    fn steps(&self) -> impl Iterator<Item = &Step> {
        self.nets
            .iter()
            .flat_map(|n| n.sigma.iter().chain(&n.colour))
    }

    /// The MLP path in words (for `info`/`bench`).
    pub fn describe(&self) -> String {
        format!(
            "layered fp32 (one straight-line dispatch per layer, up to {} outputs per invocation, {} pipelines)",
            4 * MAX_BLOCKS,
            self.layers.len()
        )
    }
}

/// A dispatch's grid: direct, or the indirect grid at this byte offset of the args buffer.
#[derive(Clone, Copy)]
enum Grid {
    Direct([u32; 3]),
    At(u64),
}
