//! Compute pipelines built from the build-time kernel table ([`crate::kernels`]): the descriptor
//! set layout (push descriptors) and push-constant range come from the reflected SPIR-V, never
//! typed by hand.

use ash::vk;

use super::context::Context;
use super::error::{GpuError, Result, VkResultExt};
use crate::kernels::{DescriptorKind, Kernel};

pub struct Pipeline {
    ctx: Context,
    pub(crate) kernel: &'static Kernel,
    pub(crate) raw: vk::Pipeline,
    pub(crate) layout: vk::PipelineLayout,
    set_layout: vk::DescriptorSetLayout,
    module: vk::ShaderModule,
}

impl Pipeline {
    /// Builds `kernel` with specialisation constants `spec` (`(GLSL name, value)`; the ids come
    /// from the reflected kernel). A name that no permutation of the kernel's source declares is
    /// an error; one this permutation's compiler removed as unused is left out.
    pub fn new(ctx: &Context, kernel: &'static Kernel, spec: &[(&str, u32)]) -> Result<Self> {
        let mut ids: Vec<(u32, u32)> = Vec::with_capacity(spec.len());
        for (name, v) in spec {
            match kernel.spec_id(name) {
                Some(id) => ids.push((id, *v)),
                None if crate::kernels::KERNELS
                    .iter()
                    .any(|k| k.source == kernel.source && k.spec_id(name).is_some()) => {}
                None => {
                    return Err(GpuError::Layout {
                        kernel: kernel.name.into(),
                        reason: format!(
                            "no specialisation constant `{name}` in {} (it has {:?})",
                            kernel.source, kernel.spec_constants
                        ),
                    })
                }
            }
        }
        let spec = ids;
        let dev = ctx.device();
        let bindings: Vec<vk::DescriptorSetLayoutBinding<'_>> = kernel
            .bindings
            .iter()
            .map(|b| {
                if b.set != 0 {
                    return Err(GpuError::Layout {
                        kernel: kernel.name.into(),
                        reason: format!(
                            "binding `{}` uses set {} (only set 0 is supported)",
                            b.name, b.set
                        ),
                    });
                }
                let ty = match b.kind {
                    DescriptorKind::Storage => vk::DescriptorType::STORAGE_BUFFER,
                    DescriptorKind::Uniform => vk::DescriptorType::UNIFORM_BUFFER,
                };
                Ok(vk::DescriptorSetLayoutBinding::default()
                    .binding(b.binding)
                    .descriptor_type(ty)
                    .descriptor_count(1)
                    .stage_flags(vk::ShaderStageFlags::COMPUTE))
            })
            .collect::<Result<_>>()?;
        let set_info = vk::DescriptorSetLayoutCreateInfo::default()
            .flags(vk::DescriptorSetLayoutCreateFlags::PUSH_DESCRIPTOR_KHR)
            .bindings(&bindings);
        // SAFETY: valid device and create info.
        let set_layout = unsafe { dev.create_descriptor_set_layout(&set_info, None) }
            .vk("vkCreateDescriptorSetLayout")?;
        let ranges = [vk::PushConstantRange::default()
            .stage_flags(vk::ShaderStageFlags::COMPUTE)
            .offset(0)
            .size(kernel.push_constant_size)];
        let set_layouts = [set_layout];
        let mut layout_info = vk::PipelineLayoutCreateInfo::default().set_layouts(&set_layouts);
        if kernel.push_constant_size > 0 {
            layout_info = layout_info.push_constant_ranges(&ranges);
        }
        // SAFETY: as above.
        let layout = unsafe { dev.create_pipeline_layout(&layout_info, None) }
            .vk("vkCreatePipelineLayout")?;
        let words = ash::util::read_spv(&mut std::io::Cursor::new(kernel.spirv)).map_err(|e| {
            GpuError::Layout {
                kernel: kernel.name.into(),
                reason: e.to_string(),
            }
        })?;
        // SAFETY: the SPIR-V was produced and validated by shaderc at build time.
        let module = unsafe {
            dev.create_shader_module(&vk::ShaderModuleCreateInfo::default().code(&words), None)
        }
        .vk("vkCreateShaderModule")?;
        let entries: Vec<vk::SpecializationMapEntry> = spec
            .iter()
            .enumerate()
            .map(|(i, (id, _))| vk::SpecializationMapEntry {
                constant_id: *id,
                offset: (i * 4) as u32,
                size: 4,
            })
            .collect();
        let data: Vec<u32> = spec.iter().map(|(_, v)| *v).collect();
        let spec_info = vk::SpecializationInfo::default()
            .map_entries(&entries)
            .data(bytemuck::cast_slice(&data));
        let stage = vk::PipelineShaderStageCreateInfo::default()
            .stage(vk::ShaderStageFlags::COMPUTE)
            .module(module)
            .name(c"main")
            .specialization_info(&spec_info);
        let info = [vk::ComputePipelineCreateInfo::default()
            .stage(stage)
            .layout(layout)];
        // SAFETY: as above; module and layout are valid.
        let raw = unsafe { dev.create_compute_pipelines(ctx.inner.pipeline_cache, &info, None) }
            .map_err(|(_, result)| GpuError::from_vk("vkCreateComputePipelines", result))?[0];
        ctx.set_name(raw, kernel.name);
        ctx.inner
            .pipelines_created
            .fetch_add(1, std::sync::atomic::Ordering::SeqCst);
        Ok(Self {
            ctx: ctx.clone(),
            kernel,
            raw,
            layout,
            set_layout,
            module,
        })
    }

    pub fn name(&self) -> &'static str {
        self.kernel.name
    }

    /// The workgroup grid for `items` work items, `per_invocation` each, at the kernel's
    /// reflected local size.
    pub fn groups(&self, items: usize, per_invocation: u32) -> [u32; 3] {
        grid(items, self.kernel.local_size[0] * per_invocation.max(1))
    }

    /// Drops the bindings the kernel does not declare (the compiler removes the ones a
    /// permutation never reads), so that one binding list serves every permutation.
    pub fn keep_declared<B>(&self, bindings: &mut Vec<(&str, B)>) {
        bindings.retain(|(name, _)| self.kernel.bindings.iter().any(|b| b.name == *name));
    }

    /// Items one workgroup takes at `per_invocation` each.
    pub fn per_group(&self, per_invocation: u32) -> u32 {
        self.kernel.local_size[0] * per_invocation.max(1)
    }
}

impl Drop for Pipeline {
    fn drop(&mut self) {
        // A pipeline may be referenced by any submitted command buffer: wait for all of them.
        // After a fault (timeout, device lost) the GPU may still use it: leak it instead.
        if let Err(e) = self.ctx.wait_idle() {
            log::debug!("pipeline `{}` left alive: {e}", self.kernel.name);
            self.ctx.note_leak(0);
            return;
        }
        let dev = self.ctx.device();
        // SAFETY: no submission that uses these objects is pending any more.
        unsafe {
            dev.destroy_pipeline(self.raw, None);
            dev.destroy_shader_module(self.module, None);
            dev.destroy_pipeline_layout(self.layout, None);
            dev.destroy_descriptor_set_layout(self.set_layout, None);
        }
    }
}

/// Workgroup grid for `items` work items of `per_group` each: x ≤ 65 535 (the guaranteed
/// `maxComputeWorkGroupCount`, lavapipe's too), the rest in y. Kernels index
/// `gl_WorkGroupID.y · gl_NumWorkGroups.x + gl_WorkGroupID.x`.
pub fn grid(items: usize, per_group: u32) -> [u32; 3] {
    let wgs = (items as u32).div_ceil(per_group).max(1);
    let gx = wgs.min(crate::abi::render::MAX_GROUPS_X as u32);
    [gx, wgs.div_ceil(gx), 1]
}
