//! VK_EXT_debug_utils messenger: validation messages go to `log`; errors also bump the
//! per-device canary ([`ValidationCanary`]) that tests check after every GPU test.

use std::ffi::{c_void, CStr};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;

use ash::vk;

/// Validation errors of every device of this process (what the CLI checks before exiting).
static PROCESS_ERRORS: AtomicU64 = AtomicU64::new(0);
static PROCESS_FIRST: Mutex<Option<String>> = Mutex::new(None);

/// The validation errors reported so far in this process, on any device, and the first message.
pub fn process_validation_errors() -> (u64, Option<String>) {
    (
        PROCESS_ERRORS.load(Ordering::SeqCst),
        PROCESS_FIRST.lock().ok().and_then(|m| m.clone()),
    )
}

/// Counts validation errors of one device and keeps the first few messages.
#[derive(Default, Debug)]
pub struct ValidationCanary {
    errors: AtomicU64,
    warnings: AtomicU64,
    messages: Mutex<Vec<String>>,
}

impl ValidationCanary {
    pub fn errors(&self) -> u64 {
        self.errors.load(Ordering::SeqCst)
    }
    pub fn warnings(&self) -> u64 {
        self.warnings.load(Ordering::SeqCst)
    }
    /// The first messages recorded (errors and warnings), for test failure reports.
    pub fn messages(&self) -> Vec<String> {
        self.messages.lock().map(|m| m.clone()).unwrap_or_default()
    }
    fn record(&self, error: bool, text: String) {
        if error {
            self.errors.fetch_add(1, Ordering::SeqCst);
            PROCESS_ERRORS.fetch_add(1, Ordering::SeqCst);
            if let Ok(mut first) = PROCESS_FIRST.lock() {
                first.get_or_insert_with(|| text.clone());
            }
        } else {
            self.warnings.fetch_add(1, Ordering::SeqCst);
        }
        if let Ok(mut m) = self.messages.lock() {
            if m.len() < 32 {
                m.push(text);
            }
        }
    }
}

/// The messenger callback. `user_data` points at the device's [`ValidationCanary`], which the
/// context keeps alive (boxed) until after the messenger is destroyed.
pub(crate) unsafe extern "system" fn messenger_callback(
    severity: vk::DebugUtilsMessageSeverityFlagsEXT,
    kind: vk::DebugUtilsMessageTypeFlagsEXT,
    data: *const vk::DebugUtilsMessengerCallbackDataEXT<'_>,
    user_data: *mut c_void,
) -> vk::Bool32 {
    // SAFETY: the loader passes a valid callback-data pointer for the duration of the call.
    let text = unsafe {
        data.as_ref()
            .and_then(|d| {
                (!d.p_message.is_null())
                    .then(|| CStr::from_ptr(d.p_message).to_string_lossy().into_owned())
            })
            .unwrap_or_default()
    };
    let is_error = severity.contains(vk::DebugUtilsMessageSeverityFlagsEXT::ERROR);
    let is_warning = severity.contains(vk::DebugUtilsMessageSeverityFlagsEXT::WARNING);
    let validation = kind.intersects(
        vk::DebugUtilsMessageTypeFlagsEXT::VALIDATION
            | vk::DebugUtilsMessageTypeFlagsEXT::PERFORMANCE,
    );
    if is_error {
        log::error!(target: "vulkan", "{text}");
    } else if is_warning {
        log::warn!(target: "vulkan", "{text}");
    } else {
        log::debug!(target: "vulkan", "{text}");
    }
    if validation && (is_error || is_warning) {
        // SAFETY: user_data is the boxed canary owned by the context, alive while the messenger is.
        if let Some(canary) = unsafe { (user_data as *const ValidationCanary).as_ref() } {
            canary.record(is_error, text);
        }
    }
    vk::FALSE
}
