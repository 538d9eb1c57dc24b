//! Recording and submission: a [`Recorder`] records dispatches (descriptors bound by name,
//! checked against the reflected table), copies and barriers into one command buffer, submits it
//! with a timeline-semaphore signal, and marks every buffer it used with that value. Submitting
//! does not block: the command buffer is retired (freed, its timestamps read) once the GPU is
//! past it (see [`super::profile`]).

use std::sync::atomic::Ordering;

use ash::vk;

use super::buffer::Buffer;
use super::context::Context;
use super::error::{GpuError, Result, VkResultExt};
use super::pipeline::Pipeline;
use super::timestamps::{InFlight, Timestamps, TIMESTAMP_CAPACITY};

/// A dispatch's workgroup grid: given, or read from a buffer on the device.
#[derive(Clone, Copy)]
enum Grid<'a> {
    Direct([u32; 3]),
    /// The `VkDispatchIndirectCommand` at this byte offset of the buffer.
    Indirect(&'a Buffer, u64),
}

/// Checks the Rust push-constant type `P` against the kernel's reflected push block: the same
/// struct name, member names and offsets.
fn check_push<P: crate::abi::PushConstants>(k: &crate::kernels::Kernel) -> Result<()> {
    let bad = |reason: String| GpuError::Layout {
        kernel: k.name.into(),
        reason,
    };
    let Some(name) = k.push_struct else {
        return if P::GLSL_NAME.is_empty() {
            Ok(())
        } else {
            Err(bad(format!(
                "declares no push constants, given {}",
                P::GLSL_NAME
            )))
        };
    };
    if name != P::GLSL_NAME {
        return Err(bad(format!(
            "push constants are {name}, given {}",
            P::GLSL_NAME
        )));
    }
    let layout = k
        .struct_layout(name)
        .ok_or_else(|| bad(format!("no reflected layout of {name}")))?;
    let same = layout.members.len() == P::MEMBERS.len()
        && layout
            .members
            .iter()
            .zip(P::MEMBERS)
            .all(|((gn, go), (rn, ro))| gn == rn && *go as usize == *ro);
    if !same {
        return Err(bad(format!(
            "{name}: GLSL members {:?}, Rust {:?}",
            layout.members,
            P::MEMBERS
        )));
    }
    Ok(())
}

pub struct Recorder<'a> {
    ctx: Context,
    cmd: vk::CommandBuffer,
    used: Vec<&'a Buffer>,
    submitted: bool,
    /// `vkEndCommandBuffer` was called (a failed submit leaves it ended, not submitted).
    ended: bool,
    timestamps: Option<Timestamps>,
    /// Prefix of the stage labels of the commands recorded next (e.g. the cascade level).
    stage: String,
    /// Buffers read and written since the last barrier: a command that touches one of them
    /// in a conflicting way (read or write after a write, write after a read) gets a barrier
    /// first; independent commands (the fg and bg stages of a level) run without one.
    since_barrier: Access,
    /// Barriers recorded and left out (for tests and profiles).
    pub(crate) barriers: (u32, u32),
}

#[derive(Default)]
struct Access {
    reads: Vec<vk::Buffer>,
    writes: Vec<vk::Buffer>,
}

impl<'a> Recorder<'a> {
    pub fn new(ctx: &Context) -> Result<Self> {
        ctx.retire(false)?;
        let dev = ctx.device();
        let pool = ctx
            .inner
            .command_pool
            .lock()
            .expect("command pool mutex poisoned");
        let info = vk::CommandBufferAllocateInfo::default()
            .command_pool(*pool)
            .level(vk::CommandBufferLevel::PRIMARY)
            .command_buffer_count(1);
        // SAFETY: the pool belongs to this device and is externally synchronised by the mutex.
        let cmd = unsafe { dev.allocate_command_buffers(&info) }.vk("vkAllocateCommandBuffers")?[0];
        drop(pool);
        // SAFETY: freshly allocated command buffer.
        unsafe {
            dev.begin_command_buffer(
                cmd,
                &vk::CommandBufferBeginInfo::default()
                    .flags(vk::CommandBufferUsageFlags::ONE_TIME_SUBMIT),
            )
        }
        .vk("vkBeginCommandBuffer")?;
        let mut rec = Self {
            ctx: ctx.clone(),
            cmd,
            used: Vec::new(),
            submitted: false,
            ended: false,
            timestamps: None,
            stage: String::new(),
            since_barrier: Access::default(),
            barriers: (0, 0),
        };
        if ctx.profiling() {
            let info = vk::QueryPoolCreateInfo::default()
                .query_type(vk::QueryType::TIMESTAMP)
                .query_count(TIMESTAMP_CAPACITY);
            // SAFETY: valid device; hostQueryReset is enabled at device creation.
            let pool = unsafe { dev.create_query_pool(&info, None) }.vk("vkCreateQueryPool")?;
            // SAFETY: the pool is new and unused; the command buffer is recording.
            unsafe {
                dev.reset_query_pool(pool, 0, TIMESTAMP_CAPACITY);
                dev.cmd_write_timestamp(rec.cmd, vk::PipelineStageFlags::BOTTOM_OF_PIPE, pool, 0);
            }
            rec.timestamps = Some(Timestamps {
                pool,
                labels: Vec::new(),
            });
        }
        Ok(rec)
    }

    /// Barriers recorded so far, and commands that needed none (they touch nothing a command
    /// since the last barrier wrote, and write nothing it read).
    pub fn barrier_counts(&self) -> (u32, u32) {
        self.barriers
    }

    /// Prefix for the stage labels of the commands recorded from now on (profiling only).
    pub fn stage(&mut self, prefix: &str) {
        self.stage = prefix.to_string();
    }

    /// Writes the timestamp that ends the command just recorded, filed under `label`.
    fn timestamp(&mut self, label: &str) {
        let Some(ts) = self.timestamps.as_mut() else {
            return;
        };
        let slot = ts.labels.len() as u32 + 1;
        if slot >= TIMESTAMP_CAPACITY {
            return; // later commands of an unusually long buffer go untimed
        }
        // SAFETY: recording; the slot was reset and is written once.
        unsafe {
            self.ctx.device().cmd_write_timestamp(
                self.cmd,
                vk::PipelineStageFlags::BOTTOM_OF_PIPE,
                ts.pool,
                slot,
            )
        };
        let label = if self.stage.is_empty() {
            label.to_string()
        } else {
            format!("{} {label}", self.stage)
        };
        ts.labels.push(label);
    }

    /// Records one dispatch of `pipeline` with `buffers` bound by their GLSL instance names and
    /// `push` as push constants, after a barrier where it reads or writes a buffer in conflict
    /// with what was recorded since the last one (see `since_barrier`).
    pub fn dispatch<P: crate::abi::PushConstants>(
        &mut self,
        pipeline: &Pipeline,
        buffers: &[(&str, &'a Buffer)],
        push: &P,
        groups: [u32; 3],
    ) -> Result<()> {
        self.record_dispatch(pipeline, buffers, push, Grid::Direct(groups))
    }

    /// Like [`Self::dispatch`], with the workgroup grid read on the device from the first 12
    /// bytes of `args` (a `VkDispatchIndirectCommand` an earlier dispatch wrote; the barrier
    /// recorded before it makes that write visible to the indirect read).
    pub fn dispatch_indirect<P: crate::abi::PushConstants>(
        &mut self,
        pipeline: &Pipeline,
        buffers: &[(&str, &'a Buffer)],
        push: &P,
        args: &'a Buffer,
    ) -> Result<()> {
        self.dispatch_indirect_at(pipeline, buffers, push, args, 0)
    }

    /// Like [`Self::dispatch_indirect`], with the grid at byte `offset` of `args` (a multiple
    /// of 4).
    pub fn dispatch_indirect_at<P: crate::abi::PushConstants>(
        &mut self,
        pipeline: &Pipeline,
        buffers: &[(&str, &'a Buffer)],
        push: &P,
        args: &'a Buffer,
        offset: u64,
    ) -> Result<()> {
        if !offset.is_multiple_of(4) || args.size() < offset + 12 {
            return Err(GpuError::Layout {
                kernel: pipeline.kernel.name.into(),
                reason: format!(
                    "indirect arguments `{}` hold {} bytes, no 12 at offset {offset}",
                    args.name(),
                    args.size()
                ),
            });
        }
        self.record_dispatch(pipeline, buffers, push, Grid::Indirect(args, offset))
    }

    fn record_dispatch<P: crate::abi::PushConstants>(
        &mut self,
        pipeline: &Pipeline,
        buffers: &[(&str, &'a Buffer)],
        push: &P,
        groups: Grid<'a>,
    ) -> Result<()> {
        let k = pipeline.kernel;
        for (name, _) in buffers {
            if !k.bindings.iter().any(|b| b.name == *name) {
                return Err(GpuError::Layout {
                    kernel: k.name.into(),
                    reason: format!("has no binding named `{name}`"),
                });
            }
        }
        // Descriptor writes, and what the dispatch reads and writes (for its barrier).
        let (mut buf_reads, mut buf_writes) = (Vec::new(), Vec::new());
        let infos: Vec<(u32, vk::DescriptorType, [vk::DescriptorBufferInfo; 1])> = k
            .bindings
            .iter()
            .map(|b| {
                let buf = buffers
                    .iter()
                    .find(|(n, _)| *n == b.name)
                    .map(|(_, buf)| *buf)
                    .ok_or_else(|| GpuError::Layout {
                        kernel: k.name.into(),
                        reason: format!("binding `{}` was not given a buffer", b.name),
                    })?;
                if b.readonly {
                    buf_reads.push(buf.raw);
                } else {
                    buf_writes.push(buf.raw);
                }
                let ty = match b.kind {
                    crate::kernels::DescriptorKind::Storage => vk::DescriptorType::STORAGE_BUFFER,
                    crate::kernels::DescriptorKind::Uniform => vk::DescriptorType::UNIFORM_BUFFER,
                };
                Ok((
                    b.binding,
                    ty,
                    [vk::DescriptorBufferInfo {
                        buffer: buf.raw,
                        offset: 0,
                        range: vk::WHOLE_SIZE,
                    }],
                ))
            })
            .collect::<Result<_>>()?;
        let writes: Vec<vk::WriteDescriptorSet<'_>> = infos
            .iter()
            .map(|(binding, ty, info)| {
                vk::WriteDescriptorSet::default()
                    .dst_binding(*binding)
                    .descriptor_type(*ty)
                    .buffer_info(info)
            })
            .collect();
        check_push::<P>(k)?;
        let bytes: &[u8] = bytemuck::bytes_of(push);
        if bytes.len() as u32 != k.push_constant_size {
            return Err(GpuError::Layout {
                kernel: k.name.into(),
                reason: format!(
                    "push constants are {} bytes, the kernel declares {}",
                    bytes.len(),
                    k.push_constant_size
                ),
            });
        }
        if let Grid::Indirect(args, _) = groups {
            buf_reads.push(args.raw);
        }
        self.order(&buf_reads, &buf_writes);
        let dev = self.ctx.device();
        // SAFETY: the command buffer is recording; pipeline, layout and buffers are alive for 'a.
        unsafe {
            dev.cmd_bind_pipeline(self.cmd, vk::PipelineBindPoint::COMPUTE, pipeline.raw);
            self.ctx.inner.push_descriptor.cmd_push_descriptor_set(
                self.cmd,
                vk::PipelineBindPoint::COMPUTE,
                pipeline.layout,
                0,
                &writes,
            );
            if !bytes.is_empty() {
                dev.cmd_push_constants(
                    self.cmd,
                    pipeline.layout,
                    vk::ShaderStageFlags::COMPUTE,
                    0,
                    bytes,
                );
            }
            match groups {
                Grid::Direct([x, y, z]) => dev.cmd_dispatch(self.cmd, x, y, z),
                Grid::Indirect(args, offset) => {
                    dev.cmd_dispatch_indirect(self.cmd, args.raw, offset)
                }
            }
        }
        self.timestamp(k.name);
        self.used.extend(buffers.iter().map(|(_, b)| *b));
        if let Grid::Indirect(args, _) = groups {
            self.used.push(args);
        }
        Ok(())
    }

    /// Copies `bytes` from the start of `src` to the start of `dst`, timed as `label`.
    pub fn copy(&mut self, src: &'a Buffer, dst: &'a Buffer, bytes: u64, label: &str) {
        let region = [vk::BufferCopy {
            src_offset: 0,
            dst_offset: 0,
            size: bytes,
        }];
        self.order(&[src.raw], &[dst.raw]);
        // SAFETY: recording; both buffers are alive for 'a and large enough (checked by callers).
        unsafe {
            self.ctx
                .device()
                .cmd_copy_buffer(self.cmd, src.raw, dst.raw, &region)
        };
        self.timestamp(label);
        self.used.push(src);
        self.used.push(dst);
    }

    /// Fills the first `bytes` of `buf` (a multiple of 4) with the word `value`, timed as `label`.
    pub fn fill(&mut self, buf: &'a Buffer, bytes: u64, value: u32, label: &str) {
        self.order(&[], &[buf.raw]);
        // SAFETY: recording; the buffer is alive for 'a, a transfer destination, and large
        // enough (checked by callers).
        unsafe {
            self.ctx
                .device()
                .cmd_fill_buffer(self.cmd, buf.raw, 0, bytes, value)
        };
        self.timestamp(label);
        self.used.push(buf);
    }

    /// Records a barrier before a command that reads `reads` and writes `writes` where it
    /// depends on a command since the last one (RAW, WAW, WAR); otherwise none.
    fn order(&mut self, reads: &[vk::Buffer], writes: &[vk::Buffer]) {
        let a = &self.since_barrier;
        let conflict = reads.iter().chain(writes).any(|b| a.writes.contains(b))
            || writes.iter().any(|b| a.reads.contains(b));
        if conflict {
            self.barrier();
        } else if !(reads.is_empty() && writes.is_empty()) {
            self.barriers.1 += 1;
        }
        self.since_barrier.reads.extend_from_slice(reads);
        self.since_barrier.writes.extend_from_slice(writes);
    }

    /// A full compute/transfer → compute/transfer/indirect-argument/host memory barrier.
    fn barrier(&mut self) {
        self.since_barrier.reads.clear();
        self.since_barrier.writes.clear();
        self.barriers.0 += 1;
        let stages = vk::PipelineStageFlags::COMPUTE_SHADER | vk::PipelineStageFlags::TRANSFER;
        let mb = [vk::MemoryBarrier::default()
            .src_access_mask(vk::AccessFlags::SHADER_WRITE | vk::AccessFlags::TRANSFER_WRITE)
            .dst_access_mask(
                vk::AccessFlags::SHADER_READ
                    | vk::AccessFlags::SHADER_WRITE
                    | vk::AccessFlags::TRANSFER_READ
                    | vk::AccessFlags::TRANSFER_WRITE
                    | vk::AccessFlags::INDIRECT_COMMAND_READ
                    | vk::AccessFlags::HOST_READ,
            )];
        // SAFETY: recording command buffer.
        unsafe {
            self.ctx.device().cmd_pipeline_barrier(
                self.cmd,
                stages,
                stages | vk::PipelineStageFlags::DRAW_INDIRECT | vk::PipelineStageFlags::HOST,
                vk::DependencyFlags::empty(),
                &mb,
                &[],
                &[],
            )
        };
    }

    /// Submits; returns the timeline value that marks completion.
    pub fn submit(mut self) -> Result<u64> {
        self.submit_inner()
    }

    fn submit_inner(&mut self) -> Result<u64> {
        // The last commands' writes made visible to the host and to the next submission.
        self.barrier();
        let dev = self.ctx.device();
        self.ended = true;
        // SAFETY: recording command buffer.
        unsafe { dev.end_command_buffer(self.cmd) }.vk("vkEndCommandBuffer")?;
        let queue = self.ctx.inner.queue.lock().expect("queue mutex poisoned");
        let value = self.ctx.inner.submitted.fetch_add(1, Ordering::SeqCst) + 1;
        let signal = [self.ctx.inner.timeline];
        let values = [value];
        let mut tl = vk::TimelineSemaphoreSubmitInfo::default().signal_semaphore_values(&values);
        let cmds = [self.cmd];
        let submit = [vk::SubmitInfo::default()
            .command_buffers(&cmds)
            .signal_semaphores(&signal)
            .push_next(&mut tl)];
        if let Some(f) = self.ctx.fault() {
            self.ctx.inner.submitted.fetch_sub(1, Ordering::SeqCst);
            return Err(GpuError::Faulted(f));
        }
        let result = if self.ctx.inner.inject_device_lost == Some(value) {
            Err(GpuError::DeviceLost {
                call: "vkQueueSubmit (injected by NERFPP_INJECT_DEVICE_LOST)",
            })
        } else {
            // SAFETY: the queue is externally synchronised by its mutex; timeline values increase.
            unsafe { dev.queue_submit(*queue, &submit, vk::Fence::null()) }.vk("vkQueueSubmit")
        };
        if let Err(e) = result {
            // Nothing was queued: the value will never be signalled (the queue lock is held, so
            // no later value was handed out).
            self.ctx.inner.submitted.fetch_sub(1, Ordering::SeqCst);
            if e.is_fault() {
                self.ctx.set_fault(&e);
            }
            return Err(e);
        }
        drop(queue);
        for b in &self.used {
            b.last_use.fetch_max(value, Ordering::SeqCst);
        }
        self.submitted = true;
        // Freed (and its timestamps read) once the GPU passes `value`.
        self.ctx.push_in_flight(InFlight {
            value,
            cmd: self.cmd,
            timestamps: self.timestamps.take(),
        });
        Ok(value)
    }

    /// Submits and waits for completion.
    pub fn finish(mut self) -> Result<()> {
        let v = self.submit_inner()?;
        self.ctx.wait(v)?;
        self.ctx.retire(false)
    }
}

impl Drop for Recorder<'_> {
    fn drop(&mut self) {
        if self.submitted {
            return; // retired by the context
        }
        let dev = self.ctx.device();
        if !self.ended {
            // SAFETY: never submitted; ending it only makes it freeable.
            let _ = unsafe { dev.end_command_buffer(self.cmd) };
        }
        if let Some(ts) = self.timestamps.take() {
            // SAFETY: never submitted, so no GPU use.
            unsafe { dev.destroy_query_pool(ts.pool, None) };
        }
        let pool = self
            .ctx
            .inner
            .command_pool
            .lock()
            .expect("command pool mutex poisoned");
        // SAFETY: never submitted; the pool is guarded by its mutex.
        unsafe { dev.free_command_buffers(*pool, &[self.cmd]) };
    }
}
