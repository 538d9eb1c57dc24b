//! The build-time kernel table: SPIR-V of every kernel permutation in `glsl/permutations`,
//! compiled by `build.rs`, with bindings, push-constant size and struct layouts reflected from
//! the SPIR-V itself (so descriptor layouts are never typed by hand).

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DescriptorKind {
    Storage,
    Uniform,
}

/// One descriptor binding, as the SPIR-V declares it; `name` is the GLSL instance name.
#[derive(Debug)]
pub struct Binding {
    pub set: u32,
    pub binding: u32,
    pub name: &'static str,
    pub kind: DescriptorKind,
    pub readonly: bool,
}

/// Member offsets of a named GLSL struct and its byte extent (last member end).
#[derive(Debug)]
pub struct StructLayout {
    pub name: &'static str,
    pub extent: u32,
    pub members: &'static [(&'static str, u32)],
}

#[derive(Debug)]
pub struct Kernel {
    pub name: &'static str,
    pub source: &'static str,
    pub defines: &'static [&'static str],
    pub spirv: &'static [u8],
    pub push_constant_size: u32,
    pub local_size: [u32; 3],
    pub bindings: &'static [Binding],
    pub structs: &'static [StructLayout],
    /// Specialisation constants the kernel declares: (GLSL name, `constant_id`).
    pub spec_constants: &'static [(&'static str, u32)],
    /// The GLSL struct its push-constant block holds (checked against the Rust type at
    /// every dispatch, see [`crate::abi::PushConstants`]).
    pub push_struct: Option<&'static str>,
}

impl Kernel {
    /// The `constant_id` of the specialisation constant `name`.
    pub fn spec_id(&self, name: &str) -> Option<u32> {
        self.spec_constants
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(_, id)| *id)
    }

    /// The struct layout named `name` as this kernel declares it.
    pub fn struct_layout(&self, name: &str) -> Option<&'static StructLayout> {
        self.structs.iter().find(|s| s.name == name)
    }
}

include!(concat!(env!("OUT_DIR"), "/kernels.rs"));

/// Looks a kernel up by permutation name.
pub fn kernel(name: &str) -> Option<&'static Kernel> {
    KERNELS.iter().find(|k| k.name == name)
}
