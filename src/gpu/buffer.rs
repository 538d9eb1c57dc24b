//! RAII storage buffers. Dropping a buffer waits for the timeline value of its last use, then
//! frees its memory, so a buffer can never be destroyed under a running dispatch.

use std::sync::atomic::{AtomicU64, Ordering};

use ash::vk;
use gpu_allocator::vulkan::{Allocation, AllocationCreateDesc, AllocationScheme};
use gpu_allocator::MemoryLocation;

use super::context::Context;
use super::error::{GpuError, Result, VkResultExt};

/// Where a buffer lives.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Memory {
    /// Device-local; host-mapped only on unified-memory devices (lavapipe).
    Device,
    /// Host-visible, written by the CPU, read by the GPU.
    Upload,
    /// Host-visible, written by the GPU, read by the CPU.
    Readback,
}

pub struct Buffer {
    pub(super) ctx: Context,
    pub(crate) raw: vk::Buffer,
    pub(super) allocation: Option<Allocation>,
    size: u64,
    name: String,
    pub(crate) last_use: AtomicU64,
}

impl Buffer {
    /// A storage buffer of `size` bytes (rounded up to 16), usable as copy source and destination.
    pub fn new(ctx: &Context, name: &str, size: u64, memory: Memory) -> Result<Self> {
        let size = size.max(16).div_ceil(16) * 16;
        if let Some(limit) = ctx.inner.memory_limit {
            let live = ctx.inner.bytes_live.load(Ordering::SeqCst);
            if live.saturating_add(size) > limit {
                return Err(GpuError::OutOfDeviceMemory {
                    what: format!(
                        "`{name}` ({size} bytes) on top of {live} live bytes exceeds the {limit}-byte limit NERFPP_DEVICE_MEMORY_LIMIT sets"
                    ),
                });
            }
        }
        let dev = ctx.device();
        let info = vk::BufferCreateInfo::default()
            .size(size)
            .usage(
                vk::BufferUsageFlags::STORAGE_BUFFER
                    | vk::BufferUsageFlags::INDIRECT_BUFFER
                    | vk::BufferUsageFlags::TRANSFER_SRC
                    | vk::BufferUsageFlags::TRANSFER_DST,
            )
            .sharing_mode(vk::SharingMode::EXCLUSIVE);
        // SAFETY: valid device and create info.
        let raw = unsafe { dev.create_buffer(&info, None) }.vk("vkCreateBuffer")?;
        // SAFETY: raw was just created on this device.
        let requirements = unsafe { dev.get_buffer_memory_requirements(raw) };
        let location = match memory {
            Memory::Device => MemoryLocation::GpuOnly,
            Memory::Upload => MemoryLocation::CpuToGpu,
            Memory::Readback => MemoryLocation::GpuToCpu,
        };
        let alloc = {
            let mut guard = ctx
                .inner
                .allocator
                .lock()
                .expect("allocator mutex poisoned");
            let allocator = guard
                .as_mut()
                .expect("allocator lives as long as the context");
            allocator.allocate(&AllocationCreateDesc {
                name,
                requirements,
                location,
                linear: true,
                allocation_scheme: AllocationScheme::GpuAllocatorManaged,
            })
        };
        let allocation = match alloc {
            Ok(a) => a,
            Err(e) => {
                // SAFETY: raw is unused.
                unsafe { dev.destroy_buffer(raw, None) };
                return Err(match e {
                    gpu_allocator::AllocationError::OutOfMemory => GpuError::OutOfDeviceMemory {
                        what: format!("`{name}` ({size} bytes)"),
                    },
                    e => GpuError::Alloc {
                        name: name.into(),
                        size,
                        reason: e.to_string(),
                    },
                });
            }
        };
        let bound =
            // SAFETY: memory and buffer belong to this device; offset satisfies the requirements.
            unsafe { dev.bind_buffer_memory(raw, allocation.memory(), allocation.offset()) };
        if let Err(e) = bound.vk("vkBindBufferMemory") {
            if let Ok(mut guard) = ctx.inner.allocator.lock() {
                if let Some(allocator) = guard.as_mut() {
                    let _ = allocator.free(allocation);
                }
            }
            // SAFETY: raw is unused (binding failed).
            unsafe { dev.destroy_buffer(raw, None) };
            return Err(e);
        }
        ctx.set_name(raw, name);
        let live = ctx.inner.bytes_live.fetch_add(size, Ordering::SeqCst) + size;
        ctx.inner.bytes_peak.fetch_max(live, Ordering::SeqCst);
        Ok(Self {
            ctx: ctx.clone(),
            raw,
            allocation: Some(allocation),
            size,
            name: name.into(),
            last_use: AtomicU64::new(0),
        })
    }

    pub fn size(&self) -> u64 {
        self.size
    }
    pub fn name(&self) -> &str {
        &self.name
    }
    pub fn is_mapped(&self) -> bool {
        self.allocation
            .as_ref()
            .map(|a| a.mapped_ptr().is_some())
            .unwrap_or(false)
    }

    pub(super) fn wait_last_use(&self) -> Result<()> {
        self.ctx.wait(self.last_use.load(Ordering::SeqCst))
    }
}

impl Drop for Buffer {
    fn drop(&mut self) {
        if let Err(e) = self.wait_last_use() {
            // The GPU may still use it (a timeout) or its state is unknown (a lost device):
            // freeing it could corrupt whatever reuses the memory. Leave it to the process exit.
            log::debug!("buffer `{}` left allocated: {e}", self.name);
            self.ctx.note_leak(self.size);
            std::mem::forget(self.allocation.take());
            return;
        }
        let dev = self.ctx.device();
        if let Some(a) = self.allocation.take() {
            if let Ok(mut guard) = self.ctx.inner.allocator.lock() {
                if let Some(allocator) = guard.as_mut() {
                    if let Err(e) = allocator.free(a) {
                        log::error!("buffer `{}`: free failed: {e}", self.name);
                    }
                }
            }
        }
        // SAFETY: the GPU has passed the buffer's last use; nothing references it any more.
        unsafe { dev.destroy_buffer(self.raw, None) };
        self.ctx
            .inner
            .bytes_live
            .fetch_sub(self.size, Ordering::SeqCst);
    }
}
