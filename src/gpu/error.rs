//! Errors of the Vulkan layer: only what a caller cannot foresee.

use ash::vk;

#[derive(Debug, thiserror::Error)]
pub enum GpuError {
    #[error("cannot load the Vulkan loader (libvulkan.so.1): {0}. Install it (Debian: libvulkan1 mesa-vulkan-drivers)")]
    Loader(String),
    #[error("{call} failed: {result:?}")]
    Vk {
        call: &'static str,
        result: vk::Result,
    },
    #[error("no Vulkan device found{0}")]
    NoDevice(String),
    #[error("device selection `{0}` matches no device; `nerfpp info` lists them")]
    NoSuchDevice(String),
    #[error("allocation of `{name}` ({size} bytes) failed: {reason}")]
    Alloc {
        name: String,
        size: u64,
        reason: String,
    },
    #[error("the device lacks {0}")]
    MissingFeature(String),
    #[error("the validation layer VK_LAYER_KHRONOS_validation was requested but is not installed (Debian: vulkan-validationlayers)")]
    NoValidationLayer,
    #[error("kernel `{kernel}`: {reason}")]
    Layout { kernel: String, reason: String },
    #[error("timed out after {0:?} waiting for the GPU")]
    Timeout(std::time::Duration),
}

pub type Result<T, E = GpuError> = std::result::Result<T, E>;

/// Maps a `vk::Result` error to [`GpuError::Vk`] naming the call.
pub(crate) trait VkResultExt<T> {
    fn vk(self, call: &'static str) -> Result<T>;
}

impl<T> VkResultExt<T> for std::result::Result<T, vk::Result> {
    fn vk(self, call: &'static str) -> Result<T> {
        self.map_err(|result| GpuError::Vk { call, result })
    }
}
