//! Device probes: the multiply-add ceiling (`alu_peak`: independent register chains, no memory
//! traffic) and the fully unrolled MLP probe (`mlp_unrolled`), each with its f64 twin.

use std::time::Instant;

use crate::gpu::{Buffer, Context, GpuError, Memory, Pipeline, Recorder};
use crate::kernels::k;

/// The device's multiply-add ceiling as its shader compiler delivers it (`alu_peak`: independent
/// register chains, no memory traffic), the yardstick the MLPs' GFLOP/s is read against.
#[derive(Clone, Debug, serde::Serialize)]
pub struct AluCeiling {
    /// Best over the unroll depths tried.
    pub gflops: f64,
    /// Steps per loop round (specialisation constant `UNROLL`) that gave it.
    pub unroll: u32,
}

/// Invocations of one `alu_peak` dispatch (512 workgroups: every llvmpipe thread gets many).
pub const ALU_PEAK_INVOCATIONS: usize = 64 * 512;
/// Independent vec4 chains per invocation (`CHAINS` in glsl/bench/alu_peak.comp).
pub const ALU_PEAK_CHAINS: usize = 8;
/// The chains' map a ← a·mul + add (its fixed point is 1, so values stay tame).
pub const ALU_PEAK_MUL: f32 = 0.999;
pub const ALU_PEAK_ADD: f32 = 1e-3;

/// The `alu_peak` kernel at one unroll depth, with its output buffer.
pub struct AluPeak {
    pipe: Pipeline,
    sink: Buffer,
    unroll: u32,
}

impl AluPeak {
    pub fn new(ctx: &Context, unroll: u32) -> Result<Self, GpuError> {
        Ok(Self {
            pipe: Pipeline::new(ctx, k::ALU_PEAK, &[("UNROLL", unroll)])?,
            sink: Buffer::new(
                ctx,
                "bench.alu_sink",
                (ALU_PEAK_INVOCATIONS * 16) as u64,
                Memory::Device,
            )?,
            unroll,
        })
    }

    /// One dispatch of `iters` rounds; returns its wall seconds.
    pub fn run(&self, ctx: &Context, iters: u32) -> Result<f64, GpuError> {
        use crate::abi::render::AluPeakPush;
        let push = AluPeakPush {
            iters,
            mul: ALU_PEAK_MUL,
            add: ALU_PEAK_ADD,
            pad0: 0,
        };
        let t = Instant::now();
        let mut rec = Recorder::new(ctx)?;
        rec.dispatch(
            &self.pipe,
            &[("sink", &self.sink)],
            &push,
            self.pipe.groups(ALU_PEAK_INVOCATIONS, 1),
        )?;
        rec.finish()?;
        Ok(t.elapsed().as_secs_f64())
    }

    /// Every invocation's sum of its chains after the last [`AluPeak::run`].
    pub fn output(&self) -> Result<Vec<[f32; 4]>, GpuError> {
        self.sink.download(ALU_PEAK_INVOCATIONS)
    }

    /// Multiply-add steps of every chain in a run of `iters` rounds.
    pub fn steps(&self, iters: u32) -> u64 {
        iters as u64 * self.unroll as u64
    }
}

/// CPU twin of `alu_peak`: one invocation's output after `steps` steps of every chain (each
/// component alike), in f64.
pub fn alu_peak_twin(invocation: usize, steps: u64) -> f64 {
    let (m, b) = (ALU_PEAK_MUL as f64, ALU_PEAK_ADD as f64);
    let fixed = b / (1.0 - m);
    (0..ALU_PEAK_CHAINS)
        .map(|c| {
            let a0 = ((invocation + c) as f32 * 1e-6) as f64;
            // n steps of a ← a·m + b in closed form.
            fixed + (a0 - fixed) * m.powf(steps as f64)
        })
        .sum()
}

/// FLOP of one `alu_peak` dispatch (a multiply-add is 2).
pub fn alu_peak_flop(unroll: u32, iters: u32) -> f64 {
    ALU_PEAK_INVOCATIONS as f64 * iters as f64 * unroll as f64 * ALU_PEAK_CHAINS as f64 * 8.0
}

/// Measures [`AluCeiling`]: for unroll depths 1 to 16, doubles the rounds until one dispatch
/// takes ≥ 0.2 s of wall clock (the first, short ones also absorb llvmpipe's compile at first
/// dispatch), and keeps the fastest rate.
pub fn alu_ceiling(ctx: &Context) -> Result<AluCeiling, GpuError> {
    let mut best = AluCeiling {
        gflops: 0.0,
        unroll: 0,
    };
    for unroll in [1u32, 2, 4, 6, 8, 16] {
        let peak = AluPeak::new(ctx, unroll)?;
        let mut iters = 16u32;
        loop {
            let s = peak.run(ctx, iters)?;
            if s >= 0.2 || iters >= 1 << 24 {
                let gflops = alu_peak_flop(unroll, iters) / s / 1e9;
                if gflops > best.gflops {
                    best = AluCeiling { gflops, unroll };
                }
                break;
            }
            iters *= 2;
        }
    }
    Ok(best)
}

/// Architecture of the `mlp_unrolled` probe (glsl/bench/mlp_unrolled.comp): `n_in` → `width`
/// → … → `width`, `depth` ReLU layers, `spt` samples per invocation.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct UnrolledShape {
    pub n_in: u32,
    pub width: u32,
    pub depth: u32,
    pub spt: u32,
}

/// The phase of the probe's inputs, x_i = sin((id + i)·1e-3 + phase).
const UNROLLED_PHASE: f32 = 0.25;

impl UnrolledShape {
    /// Floats of the weight arena, [layer][out][in + 1].
    pub fn weights(&self) -> usize {
        let (n, w) = (self.n_in as usize, self.width as usize);
        w * (n + 1) + (self.depth as usize).saturating_sub(1) * w * (w + 1)
    }

    /// Multiply-adds per sample (biases not counted).
    pub fn macs(&self) -> u64 {
        let (n, w) = (self.n_in as u64, self.width as u64);
        w * n + (self.depth as u64).saturating_sub(1) * w * w
    }

    fn check(&self) -> Result<(), String> {
        use crate::abi::render::{MAX_UNROLLED_SPT, MAX_UNROLLED_WEIGHTS, MAX_UNROLLED_WIDTH};
        let in_range = |v: u32, max: usize| (1..=max).contains(&(v as usize));
        if !in_range(self.n_in, MAX_UNROLLED_WIDTH) || !in_range(self.width, MAX_UNROLLED_WIDTH) {
            return Err(format!("widths must be 1..={MAX_UNROLLED_WIDTH}"));
        }
        if !in_range(self.spt, MAX_UNROLLED_SPT) || self.depth == 0 {
            return Err(format!(
                "samples per invocation must be 1..={MAX_UNROLLED_SPT} and depth ≥ 1"
            ));
        }
        if self.weights() > MAX_UNROLLED_WEIGHTS {
            return Err(format!(
                "{} weights do not fit the probe's shared memory ({MAX_UNROLLED_WEIGHTS})",
                self.weights()
            ));
        }
        Ok(())
    }
}

/// Seeded weights of the probe in [−0.1, 0.1), so activations stay O(1).
pub fn unrolled_probe_weights(shape: &UnrolledShape) -> Vec<f32> {
    let mut rng = crate::model::SplitMix64(7);
    (0..shape.weights())
        .map(|_| ((rng.next_f64() - 0.5) * 0.2) as f32)
        .collect()
}

/// CPU twin of `mlp_unrolled` for sample `id`: the four partial sums of the last layer, f64.
pub fn unrolled_probe_twin(shape: &UnrolledShape, weights: &[f32], id: usize) -> [f64; 4] {
    let mut x: Vec<f64> = (0..shape.n_in as usize)
        .map(|i| (((id + i) as f32 * 1e-3 + UNROLLED_PHASE) as f64).sin())
        .collect();
    let mut off = 0;
    for _ in 0..shape.depth {
        let n = x.len();
        x = (0..shape.width as usize)
            .map(|o| {
                let row = &weights[off + o * (n + 1)..off + (o + 1) * (n + 1)];
                let pre = row[n] as f64 + (0..n).map(|i| row[i] as f64 * x[i]).sum::<f64>();
                pre.max(0.0)
            })
            .collect();
        off += shape.width as usize * (n + 1);
    }
    let mut r = [0.0; 4];
    for (o, v) in x.iter().enumerate() {
        r[o % 4] += v;
    }
    r
}

/// The `mlp_unrolled` probe built for one shape, with its weights and output buffer.
pub struct UnrolledProbe {
    pipe: Pipeline,
    params: Buffer,
    sink: Buffer,
    shape: UnrolledShape,
    samples: usize,
}

impl UnrolledProbe {
    /// Builds the pipeline (llvmpipe unrolls and compiles here and at the first dispatch) for
    /// `samples` samples, rounded up to whole workgroups.
    pub fn new(ctx: &Context, shape: UnrolledShape, samples: usize) -> Result<Self, GpuError> {
        shape.check().map_err(|reason| GpuError::Layout {
            kernel: k::MLP_UNROLLED.name.into(),
            reason,
        })?;
        let per_group = (k::MLP_UNROLLED.local_size[0] * shape.spt) as usize;
        let samples = samples.max(1).div_ceil(per_group) * per_group;
        let spec = [
            ("NIN", shape.n_in),
            ("W", shape.width),
            ("DEPTH", shape.depth),
            ("S", shape.spt),
        ];
        Ok(Self {
            pipe: Pipeline::new(ctx, k::MLP_UNROLLED, &spec)?,
            params: Buffer::from_slice(
                ctx,
                "bench.unrolled_weights",
                &unrolled_probe_weights(&shape),
            )?,
            sink: Buffer::new(
                ctx,
                "bench.unrolled_sink",
                (samples * 16) as u64,
                Memory::Device,
            )?,
            shape,
            samples,
        })
    }

    /// Samples one run evaluates.
    pub fn samples(&self) -> usize {
        self.samples
    }

    /// One dispatch over every sample; returns its wall seconds.
    pub fn run(&self, ctx: &Context) -> Result<f64, GpuError> {
        let push = crate::abi::render::MlpUnrolledPush {
            n_weights: self.shape.weights() as u32,
            phase: UNROLLED_PHASE,
            ..Default::default()
        };
        let t = Instant::now();
        let mut rec = Recorder::new(ctx)?;
        rec.dispatch(
            &self.pipe,
            &[("params", &self.params), ("sink", &self.sink)],
            &push,
            self.pipe.groups(self.samples, self.shape.spt),
        )?;
        rec.finish()?;
        Ok(t.elapsed().as_secs_f64())
    }

    /// Every sample's four partial sums after the last [`UnrolledProbe::run`].
    pub fn output(&self) -> Result<Vec<[f32; 4]>, GpuError> {
        self.sink.download(self.samples)
    }
}
