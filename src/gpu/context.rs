//! The Vulkan context: the device chosen ([`super::adapter`]) on an instance
//! ([`super::instance`]), one compute queue, the allocator, one timeline semaphore, memory
//! accounting and fault handling; what it is created with is [`super::desc::ContextDesc`].

use std::ffi::{c_char, CString};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use ash::vk;
use gpu_allocator::vulkan::{Allocator, AllocatorCreateDesc};

use super::adapter::{probe, select, DeviceInfo};
use super::debug::{messenger_callback, ValidationCanary};
use super::desc::ContextDesc;
use super::error::{GpuError, Result, VkResultExt};
use super::instance::{load_entry, make_instance};

/// Shared handle to the device; cheap to clone. Dropping the last clone waits for the GPU,
/// then destroys everything in reverse order.
#[derive(Clone)]
pub struct Context {
    pub(crate) inner: Arc<Inner>,
}

pub(crate) struct Inner {
    /// Kept loaded until the instance is destroyed; never unloaded after a fault (see Drop).
    pub entry: std::mem::ManuallyDrop<ash::Entry>,
    pub instance: ash::Instance,
    pub debug: Option<(ash::ext::debug_utils::Instance, vk::DebugUtilsMessengerEXT)>,
    pub debug_device: Option<ash::ext::debug_utils::Device>,
    /// The messenger's user data: alive while the messenger is, so never freed after a fault
    /// (the messenger is then never destroyed, and the layer may still call it).
    pub canary: std::mem::ManuallyDrop<Box<ValidationCanary>>,
    pub physical: vk::PhysicalDevice,
    pub device: ash::Device,
    pub push_descriptor: ash::khr::push_descriptor::Device,
    pub queue: Mutex<vk::Queue>,
    pub queue_family: u32,
    pub allocator: Mutex<Option<Allocator>>,
    pub timeline: vk::Semaphore,
    /// Last value a submission will signal on `timeline`.
    pub submitted: AtomicU64,
    pub command_pool: Mutex<vk::CommandPool>,
    pub info: DeviceInfo,
    pub bytes_live: AtomicU64,
    pub bytes_peak: AtomicU64,
    /// Valid bits of timestamps on the compute queue (0: no timestamp queries).
    pub timestamp_valid_bits: u32,
    /// Stage times being collected (None: profiling off).
    pub profile: Mutex<Option<super::timestamps::Profile>>,
    /// Submitted command buffers not yet retired.
    pub in_flight: Mutex<Vec<super::timestamps::InFlight>>,
    /// The first fault (timeout, device lost): once set, nothing the GPU may touch is freed.
    pub fault: Mutex<Option<String>>,
    /// Whether `fault` is set: every wait and submission checks it, without the lock.
    pub faulted: std::sync::atomic::AtomicBool,
    /// Objects (and their bytes) left alive because of a fault.
    pub leaked: AtomicU64,
    pub leaked_bytes: AtomicU64,
    pub memory_limit: Option<u64>,
    pub timeout: std::time::Duration,
    pub inject_device_lost: Option<u64>,
    pub inject_lost_in_flight: Option<u64>,
    /// Every pipeline is created through this cache; `cache_file` is where it is kept.
    pub pipeline_cache: vk::PipelineCache,
    pub cache_file: Option<std::path::PathBuf>,
    /// Pipelines created since the cache was loaded (the file is rewritten only if any were).
    pub pipelines_created: AtomicU64,
}

/// The debug messenger that feeds `canary` (validation errors, warnings, info), where the
/// instance has the extension; a failure to create it is an error only with validation on.
fn make_messenger(
    entry: &ash::Entry,
    instance: &ash::Instance,
    desc: &ContextDesc,
    canary: &ValidationCanary,
) -> Result<Option<(ash::ext::debug_utils::Instance, vk::DebugUtilsMessengerEXT)>> {
    let loader = ash::ext::debug_utils::Instance::new(entry, instance);
    let info = vk::DebugUtilsMessengerCreateInfoEXT::default()
        .message_severity(
            vk::DebugUtilsMessageSeverityFlagsEXT::ERROR
                | vk::DebugUtilsMessageSeverityFlagsEXT::WARNING
                | vk::DebugUtilsMessageSeverityFlagsEXT::INFO,
        )
        .message_type(
            vk::DebugUtilsMessageTypeFlagsEXT::GENERAL
                | vk::DebugUtilsMessageTypeFlagsEXT::VALIDATION
                | vk::DebugUtilsMessageTypeFlagsEXT::PERFORMANCE,
        )
        .pfn_user_callback(Some(messenger_callback))
        .user_data(canary as *const ValidationCanary as *mut std::ffi::c_void);
    // SAFETY: the canary box outlives the messenger (destroyed first in Drop).
    match unsafe { loader.create_debug_utils_messenger(&info, None) } {
        Ok(m) => {
            if desc.inject_validation_error {
                let data = vk::DebugUtilsMessengerCallbackDataEXT::default()
                    .message(c"injected by NERFPP_INJECT_VALIDATION_ERROR");
                // SAFETY: the messenger was just created on this instance.
                unsafe {
                    loader.submit_debug_utils_message(
                        vk::DebugUtilsMessageSeverityFlagsEXT::ERROR,
                        vk::DebugUtilsMessageTypeFlagsEXT::VALIDATION,
                        &data,
                    )
                };
            }
            Ok(Some((loader, m)))
        }
        Err(e) if desc.validation => Err(GpuError::from_vk("vkCreateDebugUtilsMessengerEXT", e)),
        Err(_) => Ok(None),
    }
}

/// The logical device: one compute queue of `queue_family`, push descriptors, timeline
/// semaphores and (where listed) cooperative matrices and 16-bit storage.
fn make_device(
    instance: &ash::Instance,
    physical: vk::PhysicalDevice,
    info: &DeviceInfo,
    queue_family: u32,
) -> Result<ash::Device> {
    let priorities = [1.0f32];
    let queue_info = [vk::DeviceQueueCreateInfo::default()
        .queue_family_index(queue_family)
        .queue_priorities(&priorities)];
    let mut ext_names: Vec<*const c_char> = vec![ash::khr::push_descriptor::NAME.as_ptr()];
    if !info.cooperative_matrix.is_empty() {
        ext_names.push(ash::khr::cooperative_matrix::NAME.as_ptr());
    }
    let mut f12 = vk::PhysicalDeviceVulkan12Features::default()
        .timeline_semaphore(true)
        .shader_float16(info.shader_float16)
        .vulkan_memory_model(true)
        .host_query_reset(true);
    let mut f11 = vk::PhysicalDeviceVulkan11Features::default()
        .storage_buffer16_bit_access(info.storage_16bit);
    let base = vk::PhysicalDeviceFeatures::default().shader_float64(info.shader_float64);
    let mut coop =
        vk::PhysicalDeviceCooperativeMatrixFeaturesKHR::default().cooperative_matrix(true);
    let mut dev_info = vk::DeviceCreateInfo::default()
        .queue_create_infos(&queue_info)
        .enabled_extension_names(&ext_names)
        .enabled_features(&base)
        .push_next(&mut f12)
        .push_next(&mut f11);
    if !info.cooperative_matrix.is_empty() {
        dev_info = dev_info.push_next(&mut coop);
    }
    // SAFETY: every pointer in dev_info lives on this stack frame.
    unsafe { instance.create_device(physical, &dev_info, None) }.vk("vkCreateDevice")
}

/// The pipeline cache, started from this device's file in `cache_dir` where it holds data
/// for this device and driver, and that file.
fn make_pipeline_cache(
    device: &ash::Device,
    info: &DeviceInfo,
    cache_dir: Option<&std::path::Path>,
) -> Result<(vk::PipelineCache, Option<std::path::PathBuf>)> {
    let key = super::pipeline_cache::CacheKey {
        vendor_id: info.vendor_id,
        device_id: info.device_id,
        driver_version: info.driver_version,
        uuid: info.pipeline_cache_uuid,
    };
    let cache_file = cache_dir.map(|d| d.join(key.file_name()));
    let initial = cache_file
        .as_deref()
        .map(|p| super::pipeline_cache::load(p, &key))
        .unwrap_or_default();
    // SAFETY: valid device; the initial data was checked against this device's header.
    let pipeline_cache = unsafe {
        device.create_pipeline_cache(
            &vk::PipelineCacheCreateInfo::default().initial_data(&initial),
            None,
        )
    }
    .or_else(|_| {
        // A driver that rejects the data anyway: start empty.
        // SAFETY: as above, without initial data.
        unsafe { device.create_pipeline_cache(&vk::PipelineCacheCreateInfo::default(), None) }
    })
    .vk("vkCreatePipelineCache")?;
    Ok((pipeline_cache, cache_file))
}

impl Context {
    /// Creates the instance and device chosen by `desc`.
    pub fn new(desc: &ContextDesc) -> Result<Self> {
        let entry = load_entry()?;
        let instance = make_instance(&entry, desc.validation, desc.sync_validation)?;
        let canary = Box::<ValidationCanary>::default();
        let debug = make_messenger(&entry, &instance, desc, &canary)?;
        // SAFETY: the instance is valid.
        let pds =
            unsafe { instance.enumerate_physical_devices() }.vk("vkEnumeratePhysicalDevices")?;
        let infos: Vec<DeviceInfo> = pds
            .iter()
            .enumerate()
            .map(|(i, &pd)| probe(&entry, &instance, pd, i))
            .collect();
        let index = select(&infos, desc.device.as_deref())?;
        let info = infos[index].clone();
        let physical = pds[index];
        if !info.timeline_semaphore {
            return Err(GpuError::MissingFeature(
                "timeline semaphores (Vulkan 1.2)".into(),
            ));
        }
        if !info.push_descriptor {
            return Err(GpuError::MissingFeature("VK_KHR_push_descriptor".into()));
        }
        // SAFETY: physical belongs to instance.
        let families = unsafe { instance.get_physical_device_queue_family_properties(physical) };
        let queue_family = families
            .iter()
            .position(|f| f.queue_flags.contains(vk::QueueFlags::COMPUTE))
            .ok_or_else(|| GpuError::MissingFeature("a compute queue".into()))?
            as u32;
        let timestamp_valid_bits = families[queue_family as usize].timestamp_valid_bits;
        let device = make_device(&instance, physical, &info, queue_family)?;
        // SAFETY: the queue family/index were requested above.
        let queue = unsafe { device.get_device_queue(queue_family, 0) };
        let push_descriptor = ash::khr::push_descriptor::Device::new(&instance, &device);
        let debug_device = debug
            .as_ref()
            .map(|_| ash::ext::debug_utils::Device::new(&instance, &device));
        let mut tl_type = vk::SemaphoreTypeCreateInfo::default()
            .semaphore_type(vk::SemaphoreType::TIMELINE)
            .initial_value(0);
        // SAFETY: valid device.
        let timeline = unsafe {
            device.create_semaphore(
                &vk::SemaphoreCreateInfo::default().push_next(&mut tl_type),
                None,
            )
        }
        .vk("vkCreateSemaphore")?;
        let pool_info = vk::CommandPoolCreateInfo::default()
            .queue_family_index(queue_family)
            .flags(
                vk::CommandPoolCreateFlags::RESET_COMMAND_BUFFER
                    | vk::CommandPoolCreateFlags::TRANSIENT,
            );
        // SAFETY: valid device.
        let command_pool =
            unsafe { device.create_command_pool(&pool_info, None) }.vk("vkCreateCommandPool")?;
        let (pipeline_cache, cache_file) =
            make_pipeline_cache(&device, &info, desc.pipeline_cache.as_deref())?;
        let allocator = Allocator::new(&AllocatorCreateDesc {
            instance: instance.clone(),
            device: device.clone(),
            physical_device: physical,
            debug_settings: Default::default(),
            buffer_device_address: false,
            allocation_sizes: Default::default(),
        })
        .map_err(|e| GpuError::Alloc {
            name: "allocator".into(),
            size: 0,
            reason: e.to_string(),
        })?;
        log::info!(
            "device {}: {} ({}, {}), subgroup {}",
            info.index,
            info.name,
            info.kind,
            info.driver,
            info.subgroup_size
        );
        Ok(Self {
            inner: Arc::new(Inner {
                entry: std::mem::ManuallyDrop::new(entry),
                instance,
                debug,
                debug_device,
                canary: std::mem::ManuallyDrop::new(canary),
                physical,
                device,
                push_descriptor,
                queue: Mutex::new(queue),
                queue_family,
                allocator: Mutex::new(Some(allocator)),
                timeline,
                submitted: AtomicU64::new(0),
                command_pool: Mutex::new(command_pool),
                info,
                bytes_live: AtomicU64::new(0),
                bytes_peak: AtomicU64::new(0),
                timestamp_valid_bits,
                profile: Mutex::new(None),
                in_flight: Mutex::new(Vec::new()),
                fault: Mutex::new(None),
                faulted: std::sync::atomic::AtomicBool::new(false),
                leaked: AtomicU64::new(0),
                leaked_bytes: AtomicU64::new(0),
                memory_limit: desc.memory_limit,
                timeout: desc.timeout,
                inject_device_lost: desc.inject_device_lost,
                inject_lost_in_flight: desc.inject_lost_in_flight,
                pipeline_cache,
                cache_file,
                pipelines_created: AtomicU64::new(0),
            }),
        })
    }

    pub fn info(&self) -> &DeviceInfo {
        &self.inner.info
    }

    /// The validation canary of this device (errors seen since creation).
    pub fn canary(&self) -> &ValidationCanary {
        &self.inner.canary
    }

    /// Bytes of device buffers allocated at the peak since creation (or the last reset).
    pub fn peak_bytes(&self) -> u64 {
        self.inner.bytes_peak.load(Ordering::SeqCst)
    }

    /// Resets the peak-memory counter to the currently live bytes.
    pub fn reset_peak(&self) {
        self.inner.bytes_peak.store(
            self.inner.bytes_live.load(Ordering::SeqCst),
            Ordering::SeqCst,
        );
    }

    pub(crate) fn device(&self) -> &ash::Device {
        &self.inner.device
    }

    /// Names a Vulkan object for validation messages and debuggers.
    pub(crate) fn set_name<H: vk::Handle>(&self, handle: H, name: &str) {
        if let Some(dd) = &self.inner.debug_device {
            if let Ok(cname) = CString::new(name) {
                let info = vk::DebugUtilsObjectNameInfoEXT::default()
                    .object_handle(handle)
                    .object_name(&cname);
                // SAFETY: handle belongs to this device; naming failures are harmless.
                let _ = unsafe { dd.set_debug_utils_object_name(&info) };
            }
        }
    }

    /// The timeline value the GPU has completed.
    pub fn completed(&self) -> Result<u64> {
        // SAFETY: the semaphore belongs to this device.
        unsafe {
            self.inner
                .device
                .get_semaphore_counter_value(self.inner.timeline)
        }
        .vk("vkGetSemaphoreCounterValue")
    }

    /// The first fault of this device (a timeout or a lost device), if any.
    pub fn fault(&self) -> Option<String> {
        if !self.inner.faulted.load(Ordering::Acquire) {
            return None;
        }
        self.inner.fault.lock().ok().and_then(|f| f.clone())
    }

    /// Records a fault: from now on waits fail at once and nothing the GPU may use is freed.
    pub(crate) fn set_fault(&self, e: &GpuError) {
        if let Ok(mut f) = self.inner.fault.lock() {
            if f.is_none() {
                log::error!("device fault: {e}");
                *f = Some(e.to_string());
                self.inner.faulted.store(true, Ordering::Release);
            }
        }
    }

    /// Counts an object left alive because of a fault.
    pub(crate) fn note_leak(&self, bytes: u64) {
        self.inner.leaked.fetch_add(1, Ordering::SeqCst);
        self.inner.leaked_bytes.fetch_add(bytes, Ordering::SeqCst);
    }

    /// Objects and bytes left alive because of a fault.
    pub fn leaked(&self) -> (u64, u64) {
        (
            self.inner.leaked.load(Ordering::SeqCst),
            self.inner.leaked_bytes.load(Ordering::SeqCst),
        )
    }

    /// Blocks until the timeline reaches `value`. After a fault it fails at once, unless the
    /// GPU had already passed `value`.
    pub fn wait(&self, value: u64) -> Result<()> {
        if value == 0 {
            return Ok(());
        }
        if let Some(f) = self.fault() {
            return match self.completed() {
                Ok(done) if done >= value => Ok(()),
                _ => Err(GpuError::Faulted(f)),
            };
        }
        if let Some(n) = self.inner.inject_lost_in_flight {
            if value >= n && self.inner.submitted.load(Ordering::SeqCst) >= n {
                let e = GpuError::DeviceLost {
                    call: "vkWaitSemaphores (injected by NERFPP_INJECT_DEVICE_LOST=after:N)",
                };
                self.set_fault(&e);
                return Err(e);
            }
        }
        let timeout = self.inner.timeout;
        let sems = [self.inner.timeline];
        let vals = [value];
        let info = vk::SemaphoreWaitInfo::default()
            .semaphores(&sems)
            .values(&vals);
        // SAFETY: the semaphore belongs to this device.
        match unsafe {
            self.inner
                .device
                .wait_semaphores(&info, timeout.as_nanos() as u64)
        } {
            Ok(()) => Ok(()),
            Err(result) => {
                let e = match result {
                    vk::Result::TIMEOUT => GpuError::Timeout(timeout),
                    r => GpuError::from_vk("vkWaitSemaphores", r),
                };
                if e.is_fault() {
                    self.set_fault(&e);
                }
                Err(e)
            }
        }
    }

    /// Waits for all submitted work.
    pub fn wait_idle(&self) -> Result<()> {
        self.wait(self.inner.submitted.load(Ordering::SeqCst))
    }
}

impl Inner {
    /// Leaves every object that owns device memory or that the driver may still call to the
    /// process's exit. Returning from `drop` drops the fields that have their own `Drop`: the
    /// allocator (whose blocks would be freed under running work, reported to the messenger)
    /// is taken out and forgotten; the canary and the loader are `ManuallyDrop` and stay.
    fn leak(&mut self) {
        let alloc = match self.allocator.get_mut() {
            Ok(a) => a.take(),
            Err(poisoned) => poisoned.into_inner().take(),
        };
        std::mem::forget(alloc);
    }
}

impl Drop for Inner {
    fn drop(&mut self) {
        // After a fault (a timeout, a lost device) the GPU may still run work that uses the
        // objects below, and waiting for it may never end: leak them all (the process's exit
        // returns them) rather than hang before the error is printed.
        if self.faulted.load(Ordering::Acquire) {
            log::warn!("the device faulted: its objects are left to the process's exit");
            self.leak();
            return;
        }
        // Otherwise wait for what was submitted, at most the timeout; past it, leak likewise.
        let submitted = self.submitted.load(Ordering::SeqCst);
        if submitted > 0 {
            let (sems, vals) = ([self.timeline], [submitted]);
            let info = vk::SemaphoreWaitInfo::default()
                .semaphores(&sems)
                .values(&vals);
            let nanos = u64::try_from(self.timeout.as_nanos()).unwrap_or(u64::MAX);
            // SAFETY: the semaphore belongs to this device, which is still alive.
            if let Err(e) = unsafe { self.device.wait_semaphores(&info, nanos) } {
                log::warn!(
                    "the GPU did not finish its work within {:?} at exit ({e:?}): its objects are left to the process's exit",
                    self.timeout
                );
                self.leak();
                return;
            }
        }
        // SAFETY: last owner: every Buffer/Pipeline holds a Context clone, so none remains, and
        // the GPU has finished every submission (waited for above; nothing is submitted after
        // the last owner goes). Destroy in reverse creation order.
        unsafe {
            if let Ok(mut a) = self.allocator.lock() {
                if let Some(alloc) = a.take() {
                    alloc.report_memory_leaks(log::Level::Warn);
                    drop(alloc);
                }
            }
            if let Ok(list) = self.in_flight.lock() {
                for f in list.iter() {
                    if let Some(ts) = &f.timestamps {
                        self.device.destroy_query_pool(ts.pool, None);
                    }
                }
            }
            if let Some(path) = &self.cache_file {
                if self.pipelines_created.load(Ordering::SeqCst) > 0 {
                    // A driver that keeps nothing in it (lavapipe: the 32-byte header alone,
                    // it relies on Mesa's own disk cache) gets no file.
                    if let Ok(data) = self.device.get_pipeline_cache_data(self.pipeline_cache) {
                        if data.len() > 32 {
                            super::pipeline_cache::store(path, &data);
                        }
                    }
                }
            }
            self.device
                .destroy_pipeline_cache(self.pipeline_cache, None);
            // Destroying the pool frees the command buffers still in flight.
            if let Ok(pool) = self.command_pool.lock() {
                self.device.destroy_command_pool(*pool, None);
            }
            self.device.destroy_semaphore(self.timeline, None);
            self.device.destroy_device(None);
            if let Some((loader, m)) = self.debug.take() {
                loader.destroy_debug_utils_messenger(m, None);
            }
            self.instance.destroy_instance(None);
            // The messenger and the instance are gone: nothing calls into the canary or the
            // loader any more.
            std::mem::ManuallyDrop::drop(&mut self.canary);
            std::mem::ManuallyDrop::drop(&mut self.entry);
        }
        let _ = self.physical;
        let _ = self.queue_family;
    }
}
