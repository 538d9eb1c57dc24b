//! What a [`super::Context`] is created with: device choice, validation, memory limit,
//! timeouts and fault injection, from flags and the environment.

use super::error::{GpuError, Result};

/// How to pick and set up the device.
#[derive(Clone, Debug)]
pub struct ContextDesc {
    /// Device index (as `nerfpp info` lists them) or a case-insensitive substring of its name.
    /// `None`: first discrete GPU, else integrated, else virtual, else CPU.
    pub device: Option<String>,
    /// Enable VK_LAYER_KHRONOS_validation and route its messages to the canary.
    pub validation: bool,
    /// With `validation`: also enable synchronization validation (hazards between dispatches,
    /// copies and host access).
    pub sync_validation: bool,
    /// Cap on the bytes of live device buffers: an allocation past it fails as out of device
    /// memory (for running a big job inside a budget, and for testing the out-of-memory paths).
    pub memory_limit: Option<u64>,
    /// How long one wait for the GPU may take before the work is abandoned.
    pub timeout: std::time::Duration,
    /// Testing aid: the submission with this timeline value fails as a lost device.
    pub inject_device_lost: Option<u64>,
    /// Testing aid: the submission with this timeline value goes to the GPU, and the first
    /// wait for it reports a lost device while the work still runs (a device lost mid-frame
    /// or mid-step, with work in flight).
    pub inject_lost_in_flight: Option<u64>,
    /// Testing aid: send one validation-error message through the debug messenger when the
    /// device is created (as the layer would on a misuse), to check that it fails the command.
    pub inject_validation_error: bool,
    /// The folder of the pipeline cache (one file per device and driver,
    /// [`super::pipeline_cache`]); `None`: no cache.
    pub pipeline_cache: Option<std::path::PathBuf>,
}

/// The default [`ContextDesc::timeout`].
pub const DEFAULT_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(600);

/// Parses a byte count: digits with an optional K, M or G suffix (powers of 1024).
pub fn parse_bytes(s: &str) -> Option<u64> {
    let s = s.trim();
    let (digits, mult) = match s.char_indices().last()? {
        (i, 'k' | 'K') => (&s[..i], 1u64 << 10),
        (i, 'm' | 'M') => (&s[..i], 1 << 20),
        (i, 'g' | 'G') => (&s[..i], 1 << 30),
        _ => (s, 1),
    };
    digits.trim().parse::<u64>().ok()?.checked_mul(mult)
}

impl ContextDesc {
    /// Reads the environment: `NERFPP_DEVICE`, `NERFPP_VALIDATION` (1/true),
    /// `NERFPP_SYNC_VALIDATION` (on with validation unless 0), `NERFPP_DEVICE_MEMORY_LIMIT`
    /// (bytes, K/M/G suffix), `NERFPP_GPU_TIMEOUT_S`, `NERFPP_INJECT_DEVICE_LOST` (a
    /// submission number, for tests) and the pipeline cache's folder
    /// ([`super::pipeline_cache::dir_from_env`]). A malformed value is an error naming the
    /// variable. The only place the library reads the environment: a program that wants none
    /// of it builds the description itself.
    pub fn from_env() -> Result<Self> {
        let var = |k: &str| std::env::var(k).ok().filter(|s| !s.is_empty());
        let bad = |k: &str, v: &str, want: &str| GpuError::Env {
            var: k.to_string(),
            value: v.to_string(),
            want: want.to_string(),
        };
        let flag = |k: &str, default: bool| -> Result<bool> {
            match var(k) {
                None => Ok(default),
                Some(v) if v == "1" || v.eq_ignore_ascii_case("true") => Ok(true),
                Some(v) if v == "0" || v.eq_ignore_ascii_case("false") => Ok(false),
                Some(v) => Err(bad(k, &v, "1 or 0")),
            }
        };
        let validation = flag("NERFPP_VALIDATION", false)?;
        let sync_validation = flag("NERFPP_SYNC_VALIDATION", true)?;
        let memory_limit = match var("NERFPP_DEVICE_MEMORY_LIMIT") {
            None => None,
            Some(v) => Some(parse_bytes(&v).filter(|&b| b > 0).ok_or_else(|| {
                bad(
                    "NERFPP_DEVICE_MEMORY_LIMIT",
                    &v,
                    "a byte count > 0 such as 512M",
                )
            })?),
        };
        let timeout = match var("NERFPP_GPU_TIMEOUT_S") {
            None => DEFAULT_TIMEOUT,
            Some(v) => v
                .parse::<f64>()
                .ok()
                .filter(|s| s.is_finite() && *s > 0.0 && *s <= 1e6)
                .map(std::time::Duration::from_secs_f64)
                .ok_or_else(|| bad("NERFPP_GPU_TIMEOUT_S", &v, "seconds in (0, 1e6]"))?,
        };
        // `N`: submission N fails as a lost device; `after:N`: submission N runs and the
        // wait for it reports the device lost while it does.
        let (mut inject_device_lost, mut inject_lost_in_flight) = (None, None);
        if let Some(v) = var("NERFPP_INJECT_DEVICE_LOST") {
            let (slot, n) = match v.strip_prefix("after:") {
                Some(n) => (&mut inject_lost_in_flight, n),
                None => (&mut inject_device_lost, v.as_str()),
            };
            *slot = Some(n.parse::<u64>().ok().filter(|&n| n > 0).ok_or_else(|| {
                bad(
                    "NERFPP_INJECT_DEVICE_LOST",
                    &v,
                    "a submission number ≥ 1, or after:N",
                )
            })?);
        }
        let inject_validation_error = flag("NERFPP_INJECT_VALIDATION_ERROR", false)?;
        Ok(Self {
            inject_validation_error,
            pipeline_cache: super::pipeline_cache::dir_from_env(),
            device: var("NERFPP_DEVICE"),
            validation,
            sync_validation,
            memory_limit,
            timeout,
            inject_device_lost,
            inject_lost_in_flight,
        })
    }
}

impl Default for ContextDesc {
    fn default() -> Self {
        Self {
            device: None,
            validation: false,
            sync_validation: true,
            memory_limit: None,
            timeout: DEFAULT_TIMEOUT,
            inject_device_lost: None,
            inject_lost_in_flight: None,
            inject_validation_error: false,
            pipeline_cache: None,
        }
    }
}
