//! Moving data between the host and a [`Buffer`]: in place where the buffer is mapped, else
//! through a staging buffer and one recorded copy (the one place buffers meet the recorder, so
//! that [`super::buffer`] does not depend on [`super::submit`]).

use super::buffer::{Buffer, Memory};
use super::context::Context;
use super::error::Result;
use super::submit::Recorder;

impl Buffer {
    /// A device buffer holding `data`.
    pub fn from_slice<T: bytemuck::Pod>(ctx: &Context, name: &str, data: &[T]) -> Result<Self> {
        let mut b = Self::new(
            ctx,
            name,
            std::mem::size_of_val(data) as u64,
            Memory::Device,
        )?;
        b.upload(data)?;
        Ok(b)
    }

    /// Writes `data` at the start of the buffer (waits for the buffer's last GPU use first).
    /// Mapped buffers are written in place; others through a staging copy.
    pub fn upload<T: bytemuck::Pod>(&mut self, data: &[T]) -> Result<()> {
        let bytes: &[u8] = bytemuck::cast_slice(data);
        assert!(
            bytes.len() as u64 <= self.size(),
            "upload of {} bytes into `{}` ({} bytes)",
            bytes.len(),
            self.name(),
            self.size()
        );
        self.wait_last_use()?;
        if let Some(slice) = self.allocation.as_mut().and_then(|a| a.mapped_slice_mut()) {
            slice[..bytes.len()].copy_from_slice(bytes);
            return Ok(());
        }
        let mut staging = Buffer::new(
            &self.ctx,
            &format!("{}.staging", self.name()),
            bytes.len() as u64,
            Memory::Upload,
        )?;
        staging.upload(data)?;
        let mut rec = Recorder::new(&self.ctx)?;
        rec.copy(&staging, self, bytes.len() as u64, "upload");
        rec.finish()?;
        Ok(())
    }

    /// Reads the first `n` elements (waits for the buffer's last GPU use first).
    pub fn download<T: bytemuck::Pod>(&self, n: usize) -> Result<Vec<T>> {
        let len = n * std::mem::size_of::<T>();
        assert!(
            len as u64 <= self.size(),
            "download of {len} bytes from `{}` ({} bytes)",
            self.name(),
            self.size()
        );
        self.wait_last_use()?;
        if let Some(slice) = self.allocation.as_ref().and_then(|a| a.mapped_slice()) {
            return Ok(bytemuck::pod_collect_to_vec(&slice[..len]));
        }
        let staging = Buffer::new(
            &self.ctx,
            &format!("{}.readback", self.name()),
            len as u64,
            Memory::Readback,
        )?;
        let mut rec = Recorder::new(&self.ctx)?;
        rec.copy(self, &staging, len as u64, "download");
        rec.finish()?;
        staging.download(n)
    }
}
