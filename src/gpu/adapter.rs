//! The physical devices: what each offers (the feature probe: subgroup size, shared memory,
//! fp16, cooperative-matrix shapes) as [`DeviceInfo`], listing them, and choosing one.

use std::ffi::CStr;

use ash::vk;

use super::error::{GpuError, Result, VkResultExt};
use super::instance::{load_entry, make_instance};

/// One cooperative-matrix shape the device offers (`vkGetPhysicalDeviceCooperativeMatrixPropertiesKHR`).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CoopMatShape {
    pub m: u32,
    pub n: u32,
    pub k: u32,
    pub a: String,
    pub b: String,
    pub c: String,
    pub result: String,
    pub scope: String,
}

/// What `nerfpp info` prints about a device, and what kernels specialise on.
#[derive(Clone, Debug, Default)]
pub struct DeviceInfo {
    pub index: usize,
    pub name: String,
    pub kind: String,
    pub api_version: String,
    pub driver: String,
    pub subgroup_size: u32,
    pub min_subgroup_size: u32,
    pub max_subgroup_size: u32,
    pub max_shared_memory: u32,
    pub max_workgroup_invocations: u32,
    pub shader_float16: bool,
    pub shader_float64: bool,
    pub storage_16bit: bool,
    pub timeline_semaphore: bool,
    pub push_descriptor: bool,
    pub timestamp_period_ns: f32,
    pub cooperative_matrix: Vec<CoopMatShape>,
    pub device_local_bytes: u64,
    /// `maxStorageBufferRange`: the largest buffer a kernel can address.
    pub max_storage_buffer_range: u64,
    /// `maxComputeWorkGroupCount`.
    pub max_workgroup_count: [u32; 3],
    /// What keys the on-disk pipeline cache ([`super::pipeline_cache`]).
    pub vendor_id: u32,
    pub device_id: u32,
    pub driver_version: u32,
    pub pipeline_cache_uuid: [u8; 16],
}

fn api_string(v: u32) -> String {
    format!(
        "{}.{}.{}",
        vk::api_version_major(v),
        vk::api_version_minor(v),
        vk::api_version_patch(v)
    )
}

fn kind_rank(t: vk::PhysicalDeviceType) -> u32 {
    match t {
        vk::PhysicalDeviceType::DISCRETE_GPU => 0,
        vk::PhysicalDeviceType::INTEGRATED_GPU => 1,
        vk::PhysicalDeviceType::VIRTUAL_GPU => 2,
        vk::PhysicalDeviceType::CPU => 3,
        _ => 4,
    }
}

fn kind_name(t: vk::PhysicalDeviceType) -> &'static str {
    match t {
        vk::PhysicalDeviceType::DISCRETE_GPU => "discrete GPU",
        vk::PhysicalDeviceType::INTEGRATED_GPU => "integrated GPU",
        vk::PhysicalDeviceType::VIRTUAL_GPU => "virtual GPU",
        vk::PhysicalDeviceType::CPU => "CPU",
        _ => "other",
    }
}

fn component_name(t: vk::ComponentTypeKHR) -> String {
    match t {
        vk::ComponentTypeKHR::FLOAT16 => "f16".into(),
        vk::ComponentTypeKHR::FLOAT32 => "f32".into(),
        vk::ComponentTypeKHR::FLOAT64 => "f64".into(),
        vk::ComponentTypeKHR::SINT8 => "i8".into(),
        vk::ComponentTypeKHR::UINT8 => "u8".into(),
        vk::ComponentTypeKHR::SINT32 => "i32".into(),
        vk::ComponentTypeKHR::UINT32 => "u32".into(),
        other => format!("{other:?}"),
    }
}

fn has_extension(instance: &ash::Instance, pd: vk::PhysicalDevice, name: &CStr) -> bool {
    // SAFETY: pd comes from this instance.
    unsafe { instance.enumerate_device_extension_properties(pd) }
        .map(|exts| {
            exts.iter().any(|e| {
                e.extension_name_as_c_str()
                    .map(|n| n == name)
                    .unwrap_or(false)
            })
        })
        .unwrap_or(false)
}

pub(super) fn probe(
    entry: &ash::Entry,
    instance: &ash::Instance,
    pd: vk::PhysicalDevice,
    index: usize,
) -> DeviceInfo {
    let mut subgroup = vk::PhysicalDeviceSubgroupProperties::default();
    let mut size_ctl = vk::PhysicalDeviceSubgroupSizeControlProperties::default();
    let mut driver = vk::PhysicalDeviceDriverProperties::default();
    let mut props2 = vk::PhysicalDeviceProperties2::default()
        .push_next(&mut subgroup)
        .push_next(&mut size_ctl)
        .push_next(&mut driver);
    // SAFETY: pd belongs to instance; the pNext chain lives on this stack frame.
    unsafe { instance.get_physical_device_properties2(pd, &mut props2) };
    let p = props2.properties;
    let mut f12 = vk::PhysicalDeviceVulkan12Features::default();
    let mut f11 = vk::PhysicalDeviceVulkan11Features::default();
    let mut feats2 = vk::PhysicalDeviceFeatures2::default()
        .push_next(&mut f12)
        .push_next(&mut f11);
    // SAFETY: as above.
    unsafe { instance.get_physical_device_features2(pd, &mut feats2) };
    let shader_float64 = feats2.features.shader_float64 == vk::TRUE;
    // SAFETY: as above.
    let mem = unsafe { instance.get_physical_device_memory_properties(pd) };
    let device_local_bytes = mem
        .memory_heaps_as_slice()
        .iter()
        .filter(|h| h.flags.contains(vk::MemoryHeapFlags::DEVICE_LOCAL))
        .map(|h| h.size)
        .sum();
    let mut cooperative_matrix = Vec::new();
    if has_extension(instance, pd, ash::khr::cooperative_matrix::NAME) {
        let cm = ash::khr::cooperative_matrix::Instance::new(entry, instance);
        // SAFETY: the extension is present on pd.
        if let Ok(list) = unsafe { cm.get_physical_device_cooperative_matrix_properties(pd) } {
            for c in list {
                cooperative_matrix.push(CoopMatShape {
                    m: c.m_size,
                    n: c.n_size,
                    k: c.k_size,
                    a: component_name(c.a_type),
                    b: component_name(c.b_type),
                    c: component_name(c.c_type),
                    result: component_name(c.result_type),
                    scope: format!("{:?}", c.scope),
                });
            }
        }
    }
    let name = p
        .device_name_as_c_str()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let drv_name = driver
        .driver_name_as_c_str()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let drv_info = driver
        .driver_info_as_c_str()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    DeviceInfo {
        index,
        name,
        kind: kind_name(p.device_type).into(),
        api_version: api_string(p.api_version),
        driver: format!("{drv_name} {drv_info}").trim().to_string(),
        subgroup_size: subgroup.subgroup_size,
        min_subgroup_size: size_ctl.min_subgroup_size,
        max_subgroup_size: size_ctl.max_subgroup_size,
        max_shared_memory: p.limits.max_compute_shared_memory_size,
        max_workgroup_invocations: p.limits.max_compute_work_group_invocations,
        shader_float16: f12.shader_float16 == vk::TRUE,
        shader_float64,
        storage_16bit: f11.storage_buffer16_bit_access == vk::TRUE,
        timeline_semaphore: f12.timeline_semaphore == vk::TRUE,
        push_descriptor: has_extension(instance, pd, ash::khr::push_descriptor::NAME),
        timestamp_period_ns: p.limits.timestamp_period,
        cooperative_matrix,
        device_local_bytes,
        max_storage_buffer_range: p.limits.max_storage_buffer_range as u64,
        max_workgroup_count: p.limits.max_compute_work_group_count,
        vendor_id: p.vendor_id,
        device_id: p.device_id,
        driver_version: p.driver_version,
        pipeline_cache_uuid: p.pipeline_cache_uuid,
    }
}

/// Lists every Vulkan device without creating one (for `nerfpp info`).
pub fn list_devices() -> Result<Vec<DeviceInfo>> {
    let entry = load_entry()?;
    let instance = make_instance(&entry, false, false)?;
    // SAFETY: the instance is valid; destroyed below.
    let pds = unsafe { instance.enumerate_physical_devices() }.vk("vkEnumeratePhysicalDevices");
    let infos = pds.map(|pds| {
        pds.iter()
            .enumerate()
            .map(|(i, &pd)| probe(&entry, &instance, pd, i))
            .collect()
    });
    // SAFETY: nothing created from the instance remains.
    unsafe { instance.destroy_instance(None) };
    infos
}

pub(super) fn select(infos: &[DeviceInfo], want: Option<&str>) -> Result<usize> {
    if infos.is_empty() {
        return Err(GpuError::NoDevice(
            " (is mesa-vulkan-drivers installed? VK_ICD_FILENAMES set?)".into(),
        ));
    }
    match want {
        Some(w) => {
            if let Ok(i) = w.parse::<usize>() {
                return if i < infos.len() {
                    Ok(i)
                } else {
                    Err(GpuError::NoSuchDevice(w.into()))
                };
            }
            let lw = w.to_lowercase();
            infos
                .iter()
                .position(|d| d.name.to_lowercase().contains(&lw))
                .ok_or_else(|| GpuError::NoSuchDevice(w.into()))
        }
        None => {
            let rank = |d: &DeviceInfo| match d.kind.as_str() {
                "discrete GPU" => kind_rank(vk::PhysicalDeviceType::DISCRETE_GPU),
                "integrated GPU" => kind_rank(vk::PhysicalDeviceType::INTEGRATED_GPU),
                "virtual GPU" => kind_rank(vk::PhysicalDeviceType::VIRTUAL_GPU),
                "CPU" => kind_rank(vk::PhysicalDeviceType::CPU),
                _ => 4,
            };
            Ok(infos
                .iter()
                .min_by_key(|d| (rank(d), d.index))
                .map(|d| d.index)
                .expect("non-empty"))
        }
    }
}
