//! What profiling and the retirement of submissions keep: per-stage GPU times, a command
//! buffer's timestamp slots and labels, a submission waiting for the timeline. Plain data, held
//! by [`super::Context`] and filled by [`super::profile`] and [`super::submit`].

use std::collections::BTreeMap;

use ash::vk;

/// GPU time of one stage, summed over every command filed under its label.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct StageTime {
    pub seconds: f64,
    pub commands: u64,
}

/// Stage label → GPU time, for the work recorded since profiling was switched on.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct Profile {
    pub stages: BTreeMap<String, StageTime>,
}

impl Profile {
    pub fn total_seconds(&self) -> f64 {
        self.stages.values().map(|s| s.seconds).sum()
    }
}

/// Timestamps of one command buffer: slot 0 before the first command, slot i + 1 after command i.
pub(crate) struct Timestamps {
    pub pool: vk::QueryPool,
    pub labels: Vec<String>,
}

/// A submitted command buffer waiting for the timeline to pass `value`.
pub(crate) struct InFlight {
    pub value: u64,
    pub cmd: vk::CommandBuffer,
    pub timestamps: Option<Timestamps>,
}

/// Timestamp slots per command buffer (a render tile records a few dozen commands).
pub(crate) const TIMESTAMP_CAPACITY: u32 = 1024;
