//! Per-stage GPU time from timestamp queries, and the retirement of submitted command buffers.
//!
//! When profiling is on ([`Context::set_profiling`]), every [`super::Recorder`] owns a
//! timestamp query pool and writes one timestamp at the start and one after each recorded
//! command (dispatch or copy, barrier included); the difference is that command's GPU time,
//! filed under its label (`L0 mlp_fwd_fg`, `upload`, …). Submissions are retired — results
//! read, command buffer freed — once the timeline passes their value, so submitting never
//! blocks the host.

use std::sync::atomic::Ordering;

use ash::vk;

use super::context::Context;
use super::error::{Result, VkResultExt};
use super::timestamps::{InFlight, Profile};

impl Context {
    /// Switches per-stage timestamp profiling on (clearing what was collected) or off.
    /// Fails if the queue has no timestamp support.
    pub fn set_profiling(&self, on: bool) -> Result<()> {
        self.retire(true)?;
        if on && (self.inner.timestamp_valid_bits == 0 || self.info().timestamp_period_ns <= 0.0) {
            return Err(super::GpuError::MissingFeature(
                "timestamp queries on the compute queue".into(),
            ));
        }
        *self.inner.profile.lock().expect("profile mutex poisoned") = on.then(Profile::default);
        Ok(())
    }

    pub(crate) fn profiling(&self) -> bool {
        self.inner
            .profile
            .lock()
            .expect("profile mutex poisoned")
            .is_some()
    }

    /// Waits for all submitted work and returns the stage times collected so far (None when
    /// profiling is off). Collection continues.
    pub fn profile(&self) -> Result<Option<Profile>> {
        self.retire(true)?;
        Ok(self
            .inner
            .profile
            .lock()
            .expect("profile mutex poisoned")
            .clone())
    }

    pub(crate) fn push_in_flight(&self, f: InFlight) {
        self.inner
            .in_flight
            .lock()
            .expect("in-flight mutex poisoned")
            .push(f);
    }

    /// Frees the command buffers (and reads the timestamps) of every submission the GPU has
    /// finished; with `wait`, waits for all submitted work first.
    pub(crate) fn retire(&self, wait: bool) -> Result<()> {
        if wait {
            self.wait(self.inner.submitted.load(Ordering::SeqCst))?;
        }
        let done = self.completed()?;
        let finished: Vec<InFlight> = {
            let mut list = self
                .inner
                .in_flight
                .lock()
                .expect("in-flight mutex poisoned");
            let (finished, pending): (Vec<_>, Vec<_>) =
                list.drain(..).partition(|f| f.value <= done);
            *list = pending;
            finished
        };
        if finished.is_empty() {
            return Ok(());
        }
        let dev = self.device();
        let period_s = self.info().timestamp_period_ns as f64 * 1e-9;
        let bits = self.inner.timestamp_valid_bits;
        let mask = if bits >= 64 {
            u64::MAX
        } else {
            (1u64 << bits) - 1
        };
        let mut result = Ok(());
        for f in finished {
            if let Some(ts) = f.timestamps {
                let n = ts.labels.len() + 1;
                let mut raw = vec![0u64; n];
                // SAFETY: the pool belongs to this device; its first n queries were written by a
                // submission the timeline has passed.
                let r = unsafe {
                    dev.get_query_pool_results(
                        ts.pool,
                        0,
                        &mut raw,
                        vk::QueryResultFlags::TYPE_64 | vk::QueryResultFlags::WAIT,
                    )
                }
                .vk("vkGetQueryPoolResults");
                match r {
                    Ok(()) => {
                        if let Some(p) = self
                            .inner
                            .profile
                            .lock()
                            .expect("profile mutex poisoned")
                            .as_mut()
                        {
                            for (i, label) in ts.labels.iter().enumerate() {
                                let ticks = raw[i + 1].wrapping_sub(raw[i]) & mask;
                                let s = p.stages.entry(label.clone()).or_default();
                                s.seconds += ticks as f64 * period_s;
                                s.commands += 1;
                            }
                        }
                    }
                    Err(e) => result = Err(e),
                }
                // SAFETY: no submission uses the pool any more.
                unsafe { dev.destroy_query_pool(ts.pool, None) };
            }
            let pool = self
                .inner
                .command_pool
                .lock()
                .expect("command pool mutex poisoned");
            // SAFETY: the GPU has finished with the command buffer; the pool is guarded.
            unsafe { dev.free_command_buffers(*pool, &[f.cmd]) };
        }
        result
    }
}
