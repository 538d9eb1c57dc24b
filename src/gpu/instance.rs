//! The Vulkan instance: the loader, the validation layer and debug messenger on request.

use std::ffi::{c_char, CStr};

use ash::vk;

use super::error::{GpuError, Result, VkResultExt};

pub(super) const VALIDATION_LAYER: &CStr = c"VK_LAYER_KHRONOS_validation";

pub(super) fn load_entry() -> Result<ash::Entry> {
    // SAFETY: loading the system Vulkan loader; no other Vulkan state exists yet.
    unsafe { ash::Entry::load() }.map_err(|e| GpuError::Loader(e.to_string()))
}

pub(super) fn make_instance(
    entry: &ash::Entry,
    validation: bool,
    sync: bool,
) -> Result<ash::Instance> {
    let app = vk::ApplicationInfo::default()
        .application_name(c"nerfpp")
        .engine_name(c"nerfpp")
        .api_version(vk::API_VERSION_1_3);
    let mut layers: Vec<*const c_char> = Vec::new();
    let mut exts: Vec<*const c_char> = Vec::new();
    // SAFETY: plain enumeration on a loaded entry.
    let available_exts = unsafe { entry.enumerate_instance_extension_properties(None) }
        .vk("vkEnumerateInstanceExtensionProperties")?;
    let has_debug = available_exts.iter().any(|e| {
        e.extension_name_as_c_str()
            .map(|n| n == ash::ext::debug_utils::NAME)
            .unwrap_or(false)
    });
    if validation {
        // SAFETY: as above.
        let available = unsafe { entry.enumerate_instance_layer_properties() }
            .vk("vkEnumerateInstanceLayerProperties")?;
        if !available.iter().any(|l| {
            l.layer_name_as_c_str()
                .map(|n| n == VALIDATION_LAYER)
                .unwrap_or(false)
        }) {
            return Err(GpuError::NoValidationLayer);
        }
        layers.push(VALIDATION_LAYER.as_ptr());
    }
    if has_debug {
        exts.push(ash::ext::debug_utils::NAME.as_ptr());
    }
    // Synchronization validation through VK_EXT_validation_features (the layer provides it).
    let enables = [vk::ValidationFeatureEnableEXT::SYNCHRONIZATION_VALIDATION];
    let mut features = vk::ValidationFeaturesEXT::default().enabled_validation_features(&enables);
    let mut info = vk::InstanceCreateInfo::default()
        .application_info(&app)
        .enabled_layer_names(&layers);
    if validation && sync {
        // SAFETY: plain enumeration of the layer's own extensions.
        let layer_exts =
            unsafe { entry.enumerate_instance_extension_properties(Some(VALIDATION_LAYER)) }
                .vk("vkEnumerateInstanceExtensionProperties")?;
        let has_features = layer_exts.iter().any(|e| {
            e.extension_name_as_c_str()
                .map(|n| n == ash::ext::validation_features::NAME)
                .unwrap_or(false)
        });
        if !has_features {
            return Err(GpuError::MissingFeature(
                "VK_EXT_validation_features in the validation layer (synchronization validation; NERFPP_SYNC_VALIDATION=0 turns it off)".into(),
            ));
        }
        exts.push(ash::ext::validation_features::NAME.as_ptr());
        info = info.push_next(&mut features);
    }
    let info = info.enabled_extension_names(&exts);
    // SAFETY: all pointers in `info` outlive the call.
    unsafe { entry.create_instance(&info, None) }.vk("vkCreateInstance")
}
