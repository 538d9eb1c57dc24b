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
    #[error("the GPU did not finish within {0:?}; the work was abandoned and every buffer it could touch is left allocated until the process exits")]
    Timeout(std::time::Duration),
    #[error("the Vulkan device was lost in {call} (driver crash, GPU reset or watchdog); nothing it could touch was freed")]
    DeviceLost { call: &'static str },
    #[error("out of device memory: {what}")]
    OutOfDeviceMemory { what: String },
    #[error("out of host memory in {call}")]
    OutOfHostMemory { call: &'static str },
    #[error("{var}=`{value}`: expected {want}")]
    Env {
        var: String,
        value: String,
        want: String,
    },
    #[error("the device is unusable after an earlier fault ({0})")]
    Faulted(String),
}

impl GpuError {
    /// Whether the device is gone or abandoned (nothing it used may be freed).
    pub fn is_fault(&self) -> bool {
        matches!(
            self,
            GpuError::Timeout(_) | GpuError::DeviceLost { .. } | GpuError::Faulted(_)
        )
    }

    /// Whether this is an out-of-device-memory condition (a smaller workload may fit).
    pub fn is_out_of_memory(&self) -> bool {
        matches!(self, GpuError::OutOfDeviceMemory { .. })
    }

    /// The error for a failed Vulkan call.
    pub(crate) fn from_vk(call: &'static str, result: vk::Result) -> Self {
        match result {
            vk::Result::ERROR_DEVICE_LOST => GpuError::DeviceLost { call },
            vk::Result::ERROR_OUT_OF_DEVICE_MEMORY => GpuError::OutOfDeviceMemory {
                what: format!("{call} returned VK_ERROR_OUT_OF_DEVICE_MEMORY"),
            },
            vk::Result::ERROR_OUT_OF_HOST_MEMORY => GpuError::OutOfHostMemory { call },
            result => GpuError::Vk { call, result },
        }
    }
}

pub type Result<T, E = GpuError> = std::result::Result<T, E>;

/// Maps a `vk::Result` error to [`GpuError::Vk`] naming the call.
pub(crate) trait VkResultExt<T> {
    fn vk(self, call: &'static str) -> Result<T>;
}

impl<T> VkResultExt<T> for std::result::Result<T, vk::Result> {
    fn vk(self, call: &'static str) -> Result<T> {
        self.map_err(|result| GpuError::from_vk(call, result))
    }
}
