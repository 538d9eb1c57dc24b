//! The compacted MLP of a level that leaves samples out (known-empty space, a spent
//! foreground's background, early ray termination, per-ray importance counts): the kernels
//! `cull_*`, `dispatch_args`, the MLP's indirect dispatch and `march_*`, per segment.

use super::layered::Compacted;
use super::{
    layered, mlp_bindings, record_composite, ForwardPipes, LevelIo, LevelOptions, LevelSize,
    MlpParams, VolumeMlp,
};
use crate::abi::render::{CullPush, DispatchArgsPush, MarchPush, MlpFwdPush, LIVE_IDS};
use crate::gpu::{Buffer, GpuError, Recorder};
use crate::model::Volume;

/// The MLP over the samples a level does not leave out: per segment, `cull_*` compacts the
/// samples still needed into `live`, `dispatch_args` sizes the MLP's grid by their count on
/// the device, the MLP evaluates them (indirect), and `march_*` composites the segment into
/// the rays' transmittance (early ray termination only).
#[allow(clippy::too_many_arguments)]
pub(super) fn record_culled_mlp<'a>(
    rec: &mut Recorder<'a>,
    pipes: &'a ForwardPipes,
    io: &LevelIo<'a>,
    mlp: &MlpParams<'a>,
    opts: &LevelOptions,
    vm: VolumeMlp<'a>,
    mut push: MlpFwdPush,
    size: LevelSize,
) -> Result<(), GpuError> {
    let LevelSize { m, n, n_s } = size;
    let total = size.samples();
    let VolumeMlp {
        pipe,
        z,
        raw,
        volume,
        v,
    } = vm;
    let (Some(cp), Some(cio)) = (pipes.cull.as_ref(), io.cull_io) else {
        return Err(GpuError::Layout {
            kernel: pipe.kernel.name.into(),
            reason: "samples left out without cull pipelines or their buffers".into(),
        });
    };
    let live = cio.live;
    let grid_ref = io.grid.map(|g| g[v]);
    let spent = volume == Volume::Bg && opts.spent_below > 0.0;
    let stop = opts.stop_below > 0.0;
    let seg = if stop {
        (opts.segment.max(1) as usize).min(n_s)
    } else {
        n_s
    };
    let mut cbind: Vec<(&str, &'a Buffer)> = vec![
        ("rays", io.rays),
        ("z", z),
        ("raw", raw),
        ("live", live[v]),
        ("trans", cio.trans),
        // Unused bindings get any buffer (the kernel does not read them then).
        ("occ", grid_ref.map_or(live[v], |g| g.bits)),
        ("mask", cio.mask.map_or(live[v], |m| m[v])),
    ];
    if volume == Volume::Bg {
        if spent {
            // The foreground's transmittance per ray, before the background runs.
            record_composite(rec, pipes, io, size, opts.write_weights, true)?;
        }
        cbind.push(("spent", io.out));
    }
    cp.cull[v].keep_declared(&mut cbind);
    if stop && volume == Volume::Fg {
        rec.fill(cio.trans, (n * 4) as u64, 1.0f32.to_bits(), "march reset");
    }
    push.compacted = 1;
    let mut bind = mlp_bindings(io, vm);
    bind.push(("live", live[v]));
    let per_group = mlp.bind(pipe, &mut bind);
    for first in (0..n_s).step_by(seg) {
        let len = seg.min(n_s - first);
        rec.fill(live[v], (LIVE_IDS * 4) as u64, 0, "cull reset");
        let cpush = CullPush {
            n_samples: total as u32,
            samples_per_ray: n_s as u32,
            spent_below: if spent { opts.spent_below } else { 0.0 },
            grid_res: grid_ref.map_or(0, |g| g.res),
            grid_word: grid_ref.map_or(0, |g| g.word),
            stop_below: opts.stop_below,
            seg_first: first as u32,
            seg_len: len as u32,
            write_mask: u32::from(cio.mask.is_some()),
            empty_intervals: u32::from(opts.adaptive > 0.0),
            ..Default::default()
        };
        rec.dispatch(&cp.cull[v], &cbind, &cpush, cp.cull[v].groups(n * len, 1))?;
        let stat = (2 * m + v) as u32;
        let list = ListMlp {
            push: &push,
            bind: &bind,
            per_group,
            stat,
            max: n * len,
        };
        record_list_mlp(rec, pipes, cp, io, mlp, vm, cio, list)?;
        if stop && (first + len < n_s || (volume == Volume::Fg && opts.background)) {
            let mpush = MarchPush {
                n_rays: n as u32,
                samples_per_ray: n_s as u32,
                seg_first: first as u32,
                seg_len: len as u32,
            };
            let mut mbind: Vec<(&str, &'a Buffer)> = vec![
                ("rays", io.rays),
                ("far", io.far),
                ("z", z),
                ("raw", raw),
                ("trans", cio.trans),
            ];
            cp.march[v].keep_declared(&mut mbind);
            rec.dispatch(&cp.march[v], &mbind, &mpush, cp.march[v].groups(n, 1))?;
        }
    }
    if cio.mask.is_some() && seg < n_s {
        // Training: `live` holds the last segment's samples; the backward carries back every
        // segment's, so gather them again from the masks the segments wrote.
        rec.fill(live[v], (LIVE_IDS * 4) as u64, 0, "cull reset");
        let cpush = CullPush {
            n_samples: total as u32,
            samples_per_ray: n_s as u32,
            from_mask: 1,
            ..Default::default()
        };
        rec.dispatch(&cp.cull[v], &cbind, &cpush, cp.cull[v].groups(total, 1))?;
    }
    Ok(())
}

/// What the MLP over one segment's compacted list is dispatched with.
struct ListMlp<'p, 'a> {
    push: &'p MlpFwdPush,
    bind: &'p [(&'static str, &'a Buffer)],
    per_group: u32,
    /// Index into `stats` the list's length is added to.
    stat: u32,
    /// Most samples the list can hold (the segment's).
    max: usize,
}

/// The MLP over a segment's compacted list: the layered MLP, which sizes its own grids on the
/// device, or `dispatch_args` and the fused kernel's indirect dispatch.
#[allow(clippy::too_many_arguments)]
fn record_list_mlp<'a>(
    rec: &mut Recorder<'a>,
    pipes: &'a ForwardPipes,
    cp: &'a super::CullPipes,
    io: &LevelIo<'a>,
    mlp: &MlpParams<'a>,
    vm: VolumeMlp<'a>,
    cio: super::CullIo<'a>,
    list: ListMlp<'_, 'a>,
) -> Result<(), GpuError> {
    let live = cio.live[vm.v];
    if let Some((l, params, nets)) = layered(pipes, mlp, io) {
        let c = Compacted {
            live,
            stats: cio.stats,
            stat: list.stat,
        };
        let lp = MlpFwdPush {
            n_samples: list.max as u32,
            ..*list.push
        };
        return l.record(
            rec,
            params,
            nets,
            [io.rays, vm.z, vm.raw],
            vm.v,
            &lp,
            Some(c),
        );
    }
    let apush = DispatchArgsPush {
        per_group: list.per_group,
        stat: list.stat,
        ..Default::default()
    };
    rec.dispatch(
        &cp.dispatch_args,
        &[("live", live), ("args", cio.args), ("stats", cio.stats)],
        &apush,
        [1, 1, 1],
    )?;
    rec.dispatch_indirect(vm.pipe, list.bind, list.push, cio.args)
}
