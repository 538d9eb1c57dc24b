//! Compiles every kernel permutation in `glsl/` to SPIR-V with shaderc and reflects each module
//! into `OUT_DIR/kernels.rs`: bindings (set, binding, name, kind, readonly), push-constant size,
//! local size and the member offsets of every named struct (checked against the Rust ABI structs
//! by `tests/abi_layout.rs`). All compile errors are reported together.

use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use rspirv::dr::{Instruction, Module, Operand};
use rspirv::spirv::{Decoration, Op, StorageClass};

struct Permutation {
    name: String,
    source: PathBuf,
    defines: Vec<(String, Option<String>)>,
}

fn read_permutations(glsl: &Path) -> Result<Vec<Permutation>, String> {
    let list = glsl.join("permutations");
    let text = std::fs::read_to_string(&list).map_err(|e| format!("{}: {e}", list.display()))?;
    let mut perms = Vec::new();
    for (lineno, line) in text.lines().enumerate() {
        let line = line.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let (name, rest) = line.split_once(':').ok_or_else(|| {
            format!(
                "{}:{}: expected `name: source.comp [DEFINE[=value] ...]`",
                list.display(),
                lineno + 1
            )
        })?;
        let mut words = rest.split_whitespace();
        let source = words
            .next()
            .ok_or_else(|| format!("{}:{}: missing source file", list.display(), lineno + 1))?;
        let defines = words
            .map(|w| match w.split_once('=') {
                Some((k, v)) => (k.to_string(), Some(v.to_string())),
                None => (w.to_string(), None),
            })
            .collect();
        perms.push(Permutation {
            name: name.trim().to_string(),
            source: glsl.join(source),
            defines,
        });
    }
    Ok(perms)
}

fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
    if let Ok(rd) = std::fs::read_dir(dir) {
        for e in rd.flatten() {
            let p = e.path();
            if p.is_dir() {
                walk(&p, out);
            } else {
                out.push(p);
            }
        }
    }
}

#[derive(Default)]
struct Reflection {
    bindings: Vec<(u32, u32, String, &'static str, bool)>,
    push_size: u32,
    local_size: [u32; 3],
    structs: Vec<StructRow>,
    /// Specialisation constants: (name, SpecId).
    spec_constants: Vec<(String, u32)>,
    /// The struct type the push-constant block holds (`Push_ { X pc; }` → `X`).
    push_struct: Option<String>,
}

/// The module-level part of a SPIR-V module that reflection reads (header, names, decorations,
/// types, globals — everything before the first OpFunction), without the instructions that
/// rspirv 0.12's grammar does not know (OpTypeCooperativeMatrixKHR). The module itself is
/// validated whole by `spirv_val`.
fn reflection_words(words: &[u32]) -> Vec<u32> {
    const OP_FUNCTION: u32 = 54;
    const OP_TYPE_COOPERATIVE_MATRIX_KHR: u32 = 4456;
    let mut out = words[..5.min(words.len())].to_vec();
    let mut i = 5;
    while i < words.len() {
        let (len, op) = ((words[i] >> 16) as usize, words[i] & 0xffff);
        if len == 0 || op == OP_FUNCTION {
            break;
        }
        if op != OP_TYPE_COOPERATIVE_MATRIX_KHR {
            out.extend_from_slice(&words[i..(i + len).min(words.len())]);
        }
        i += len;
    }
    out
}

/// The decorations of an id (or a struct member) with their first literal.
type Decorations = Vec<(Decoration, Option<u32>)>;

/// A module's names and decorations by id, and its types and constants by result id.
struct Spirv<'m> {
    names: HashMap<u32, String>,
    member_names: HashMap<(u32, u32), String>,
    decos: HashMap<u32, Decorations>,
    member_decos: HashMap<(u32, u32), Decorations>,
    types: HashMap<u32, &'m Instruction>,
}

impl<'m> Spirv<'m> {
    fn new(module: &'m Module) -> Self {
        let mut names: HashMap<u32, String> = HashMap::new();
        let mut member_names: HashMap<(u32, u32), String> = HashMap::new();
        for i in &module.debug_names {
            match i.class.opcode {
                Op::Name => {
                    if let (Operand::IdRef(id), Operand::LiteralString(s)) =
                        (&i.operands[0], &i.operands[1])
                    {
                        names.insert(*id, s.clone());
                    }
                }
                Op::MemberName => {
                    if let (
                        Operand::IdRef(id),
                        Operand::LiteralBit32(m),
                        Operand::LiteralString(s),
                    ) = (&i.operands[0], &i.operands[1], &i.operands[2])
                    {
                        member_names.insert((*id, *m), s.clone());
                    }
                }
                _ => {}
            }
        }
        let mut decos: HashMap<u32, Decorations> = HashMap::new();
        let mut member_decos: HashMap<(u32, u32), Decorations> = HashMap::new();
        for i in &module.annotations {
            let lit = |k: usize| match i.operands.get(k) {
                Some(Operand::LiteralBit32(v)) => Some(*v),
                _ => None,
            };
            match i.class.opcode {
                Op::Decorate => {
                    if let (Operand::IdRef(id), Operand::Decoration(d)) =
                        (&i.operands[0], &i.operands[1])
                    {
                        decos.entry(*id).or_default().push((*d, lit(2)));
                    }
                }
                Op::MemberDecorate => {
                    if let (Operand::IdRef(id), Operand::LiteralBit32(m), Operand::Decoration(d)) =
                        (&i.operands[0], &i.operands[1], &i.operands[2])
                    {
                        member_decos
                            .entry((*id, *m))
                            .or_default()
                            .push((*d, lit(3)));
                    }
                }
                _ => {}
            }
        }
        let types: HashMap<u32, &Instruction> = module
            .types_global_values
            .iter()
            .filter_map(|i| i.result_id.map(|id| (id, i)))
            .collect();
        Self {
            names,
            member_names,
            decos,
            member_decos,
            types,
        }
    }

    fn deco(&self, id: u32, d: Decoration) -> Option<u32> {
        self.decos
            .get(&id)
            .and_then(|v| v.iter().find(|(x, _)| *x == d).map(|(_, v)| v.unwrap_or(1)))
    }

    fn mdeco(&self, id: u32, m: u32, d: Decoration) -> Option<u32> {
        self.member_decos
            .get(&(id, m))
            .and_then(|v| v.iter().find(|(x, _)| *x == d).map(|(_, v)| v.unwrap_or(1)))
    }

    fn constant(&self, id: u32) -> Option<u32> {
        self.types
            .get(&id)
            .and_then(|i| match (i.class.opcode, i.operands.first()) {
                (Op::Constant | Op::SpecConstant, Some(Operand::LiteralBit32(v))) => Some(*v),
                _ => None,
            })
    }

    /// Byte extent of a type under its explicit layout decorations.
    fn size_of(&self, id: u32) -> u32 {
        let Some(t) = self.types.get(&id) else {
            return 0;
        };
        let id_op = |k: usize| match t.operands.get(k) {
            Some(Operand::IdRef(v)) => *v,
            _ => 0,
        };
        match t.class.opcode {
            Op::TypeInt | Op::TypeFloat => match t.operands.first() {
                Some(Operand::LiteralBit32(w)) => w / 8,
                _ => 4,
            },
            Op::TypeBool => 4,
            Op::TypeVector => {
                let n = match t.operands.get(1) {
                    Some(Operand::LiteralBit32(n)) => *n,
                    _ => 1,
                };
                n * self.size_of(id_op(0))
            }
            Op::TypeArray => {
                let stride = self
                    .deco(id, Decoration::ArrayStride)
                    .unwrap_or_else(|| self.size_of(id_op(0)));
                stride * self.constant(id_op(1)).unwrap_or(0)
            }
            Op::TypeRuntimeArray => 0,
            Op::TypeStruct => (0..t.operands.len() as u32)
                .map(|m| {
                    let mt = match &t.operands[m as usize] {
                        Operand::IdRef(v) => *v,
                        _ => 0,
                    };
                    self.mdeco(id, m, Decoration::Offset).unwrap_or(0) + self.size_of(mt)
                })
                .max()
                .unwrap_or(0),
            _ => 0,
        }
    }

    /// A named struct whose every member has a name and an offset: (name, extent, members).
    fn named_struct(&self, i: &Instruction) -> Option<StructRow> {
        let id = i.result_id.expect("struct has an id");
        let name = self.names.get(&id).filter(|n| !n.is_empty())?;
        let members: Vec<(String, u32)> = (0..i.operands.len() as u32)
            .filter_map(|m| {
                Some((
                    self.member_names.get(&(id, m))?.clone(),
                    self.mdeco(id, m, Decoration::Offset)?,
                ))
            })
            .collect();
        (members.len() == i.operands.len()).then(|| (name.clone(), self.size_of(id), members))
    }

    /// A variable's push-constant block or buffer binding, into `r`.
    fn variable(&self, i: &Instruction, r: &mut Reflection) -> Result<(), String> {
        let Some(Operand::StorageClass(sc)) = i.operands.first() else {
            return Ok(());
        };
        let var = i.result_id.expect("variable has an id");
        let ptr = self
            .types
            .get(&i.result_type.expect("variable has a type"))
            .expect("pointer type");
        let pointee = match ptr.operands.get(1) {
            Some(Operand::IdRef(v)) => *v,
            _ => return Ok(()),
        };
        match sc {
            StorageClass::PushConstant => {
                r.push_size = self.size_of(pointee);
                r.push_struct = self
                    .types
                    .get(&pointee)
                    .and_then(|st| match st.operands.first() {
                        Some(Operand::IdRef(member)) => self.names.get(member).cloned(),
                        _ => None,
                    })
                    .filter(|n| !n.is_empty());
            }
            StorageClass::StorageBuffer | StorageClass::Uniform => {
                let st = self.types.get(&pointee).expect("block type");
                let n_members = st.operands.len() as u32;
                let readonly = self.deco(var, Decoration::NonWritable).is_some()
                    || (0..n_members)
                        .all(|m| self.mdeco(pointee, m, Decoration::NonWritable).is_some());
                let kind = if *sc == StorageClass::Uniform
                    && self.deco(pointee, Decoration::BufferBlock).is_none()
                {
                    "Uniform"
                } else {
                    "Storage"
                };
                let name = self
                    .names
                    .get(&var)
                    .filter(|n| !n.is_empty())
                    .or_else(|| self.names.get(&pointee))
                    .cloned()
                    .unwrap_or_default();
                let set = self.deco(var, Decoration::DescriptorSet).unwrap_or(0);
                let binding = self
                    .deco(var, Decoration::Binding)
                    .ok_or_else(|| format!("buffer `{name}` has no binding"))?;
                r.bindings.push((set, binding, name, kind, readonly));
            }
            _ => {}
        }
        Ok(())
    }

    /// The workgroup size an execution mode states (literal, or by constant ids).
    fn local_size(&self, i: &Instruction) -> Option<[u32; 3]> {
        let Some(Operand::ExecutionMode(m)) = i.operands.get(1) else {
            return None;
        };
        let lits: Vec<u32> = i.operands[2..]
            .iter()
            .filter_map(|o| match o {
                Operand::LiteralBit32(v) => Some(*v),
                _ => None,
            })
            .collect();
        let ids: Vec<u32> = i.operands[2..]
            .iter()
            .filter_map(|o| match o {
                Operand::IdRef(v) => Some(*v),
                _ => None,
            })
            .collect();
        match m {
            rspirv::spirv::ExecutionMode::LocalSize if lits.len() == 3 => {
                Some([lits[0], lits[1], lits[2]])
            }
            rspirv::spirv::ExecutionMode::LocalSizeId if ids.len() == 3 => {
                Some([ids[0], ids[1], ids[2]].map(|id| self.constant(id).unwrap_or(0)))
            }
            _ => None,
        }
    }
}

/// A struct's name, byte extent and (member, offset) list.
type StructRow = (String, u32, Vec<(String, u32)>);

fn reflect(words: &[u32]) -> Result<Reflection, String> {
    let words = reflection_words(words);
    let module: Module = rspirv::dr::load_words(&words).map_err(|e| e.to_string())?;
    let spv = Spirv::new(&module);
    let mut r = Reflection::default();
    for i in &module.types_global_values {
        if i.class.opcode == Op::TypeStruct {
            if let Some(row) = spv.named_struct(i) {
                r.structs.push(row);
            }
        }
        if i.class.opcode == Op::Variable {
            spv.variable(i, &mut r)?;
        }
    }
    r.bindings.sort_by_key(|b| (b.0, b.1));
    for i in &module.types_global_values {
        if matches!(
            i.class.opcode,
            Op::SpecConstant | Op::SpecConstantTrue | Op::SpecConstantFalse
        ) {
            let id = i.result_id.expect("constant has an id");
            if let Some(spec_id) = spv.deco(id, Decoration::SpecId) {
                let name = spv
                    .names
                    .get(&id)
                    .filter(|n| !n.is_empty())
                    .ok_or_else(|| format!("specialisation constant {spec_id} has no name"))?;
                r.spec_constants.push((name.clone(), spec_id));
            }
        }
    }
    r.spec_constants.sort_by_key(|c| c.1);
    for i in &module.execution_modes {
        if let Some(size) = spv.local_size(i) {
            r.local_size = size;
        }
    }
    Ok(r)
}

// The SPIR-V validator (`spirv-val`) of the SPIRV-Tools that shaderc's source build links into
// this build script (libshaderc_combined): every kernel is validated for Vulkan 1.3.
#[repr(C)]
struct SpvPosition {
    line: usize,
    column: usize,
    index: usize,
}
#[repr(C)]
struct SpvDiagnostic {
    position: SpvPosition,
    error: *const std::os::raw::c_char,
    is_text_source: bool,
}
/// `SPV_ENV_VULKAN_1_3` of `spv_target_env` (libspirv.h).
const SPV_ENV_VULKAN_1_3: i32 = 25;
extern "C" {
    fn spvContextCreate(env: i32) -> *mut std::ffi::c_void;
    fn spvContextDestroy(ctx: *mut std::ffi::c_void);
    fn spvValidateBinary(
        ctx: *const std::ffi::c_void,
        words: *const u32,
        num_words: usize,
        diagnostic: *mut *mut SpvDiagnostic,
    ) -> i32;
    fn spvDiagnosticDestroy(diagnostic: *mut SpvDiagnostic);
}

/// Runs the SPIR-V validator over one module; `Err` carries its message.
fn spirv_val(words: &[u32]) -> Result<(), String> {
    // SAFETY: plain C API; the context and diagnostic are created and destroyed here, `words`
    // outlives the call.
    unsafe {
        let ctx = spvContextCreate(SPV_ENV_VULKAN_1_3);
        if ctx.is_null() {
            return Err("spvContextCreate failed".into());
        }
        let mut diag: *mut SpvDiagnostic = std::ptr::null_mut();
        let r = spvValidateBinary(ctx, words.as_ptr(), words.len(), &mut diag);
        let msg = if diag.is_null() || (*diag).error.is_null() {
            format!("spvValidateBinary returned {r}")
        } else {
            std::ffi::CStr::from_ptr((*diag).error)
                .to_string_lossy()
                .into_owned()
        };
        if !diag.is_null() {
            spvDiagnosticDestroy(diag);
        }
        spvContextDestroy(ctx);
        if r == 0 {
            Ok(())
        } else {
            Err(msg)
        }
    }
}

/// shaderc's options for permutation `p`: Vulkan 1.3, SPIR-V 1.6, optimised, warnings as
/// errors, debug names (reflection reads them), its defines, includes from `glsl`.
fn compile_options(p: &Permutation, glsl: &Path) -> shaderc::CompileOptions<'static> {
    let mut opts = shaderc::CompileOptions::new().expect("shaderc options");
    opts.set_target_env(
        shaderc::TargetEnv::Vulkan,
        shaderc::EnvVersion::Vulkan1_3 as u32,
    );
    opts.set_target_spirv(shaderc::SpirvVersion::V1_6);
    opts.set_source_language(shaderc::SourceLanguage::GLSL);
    opts.set_optimization_level(shaderc::OptimizationLevel::Performance);
    opts.set_warnings_as_errors();
    opts.set_generate_debug_info();
    for (k, v) in &p.defines {
        opts.add_macro_definition(k, v.as_deref());
    }
    let glsl_root = glsl.to_path_buf();
    opts.set_include_callback(move |requested, ty, requester, _depth| {
        let base = match ty {
            shaderc::IncludeType::Relative => Path::new(requester)
                .parent()
                .map(Path::to_path_buf)
                .unwrap_or_else(|| glsl_root.clone()),
            shaderc::IncludeType::Standard => glsl_root.clone(),
        };
        let candidates = [base.join(requested), glsl_root.join(requested)];
        for c in candidates {
            if let Ok(content) = std::fs::read_to_string(&c) {
                return Ok(shaderc::ResolvedInclude {
                    resolved_name: c.display().to_string(),
                    content,
                });
            }
        }
        Err(format!(
            "include `{requested}` not found (searched relative to {requester} and glsl/)"
        ))
    });
    opts
}

/// Kernel `p`'s row of the kernel table: its name, source, defines, SPIR-V file, push
/// constants, local size, bindings, struct layouts and specialisation constants.
fn table_entry(table: &mut String, p: &Permutation, root: &Path, spv: &Path, refl: &Reflection) {
    let defines: Vec<String> = p
        .defines
        .iter()
        .map(|(k, v)| match v {
            Some(v) => format!("{k}={v}"),
            None => k.clone(),
        })
        .collect();
    writeln!(table, "    Kernel {{ name: {:?}, source: {:?}, defines: &{:?}, spirv: include_bytes!({:?}), push_constant_size: {}, local_size: {:?},", p.name, p.source.strip_prefix(root).unwrap_or(&p.source).display().to_string(), defines, spv.display().to_string(), refl.push_size, refl.local_size).ok();
    writeln!(table, "        bindings: &[").ok();
    for (set, binding, name, kind, ro) in &refl.bindings {
        writeln!(table, "            Binding {{ set: {set}, binding: {binding}, name: {name:?}, kind: DescriptorKind::{kind}, readonly: {ro} }},").ok();
    }
    writeln!(table, "        ],\n        structs: &[").ok();
    for (name, size, members) in &refl.structs {
        writeln!(
            table,
            "            StructLayout {{ name: {name:?}, extent: {size}, members: &{members:?} }},"
        )
        .ok();
    }
    writeln!(
        table,
        "        ],\n        spec_constants: &{:?},\n        push_struct: {:?},\n    }},",
        refl.spec_constants
            .iter()
            .map(|(n, i)| (n.as_str(), *i))
            .collect::<Vec<_>>(),
        refl.push_struct.as_deref()
    )
    .ok();
}

fn main() {
    let root =
        PathBuf::from(std::env::var("CARGO_MANIFEST_DIR").expect("cargo sets CARGO_MANIFEST_DIR"));
    let glsl = root.join("glsl");
    let out = PathBuf::from(std::env::var("OUT_DIR").expect("cargo sets OUT_DIR"));
    println!("cargo:rerun-if-changed=glsl");
    let mut files = Vec::new();
    walk(&glsl, &mut files);
    for f in &files {
        println!("cargo:rerun-if-changed={}", f.display());
    }
    let perms = match read_permutations(&glsl) {
        Ok(p) => p,
        Err(e) => panic!("{e}"),
    };
    let mut errors: Vec<String> = Vec::new();
    for f in files
        .iter()
        .filter(|f| f.extension().map(|e| e == "comp").unwrap_or(false))
    {
        if !perms.iter().any(|p| &p.source == f) {
            errors.push(format!("{}: not listed in glsl/permutations", f.display()));
        }
    }
    let compiler = shaderc::Compiler::new().expect("shaderc compiler");
    let mut table = String::new();
    let mut consts = String::new();
    writeln!(table, "pub static KERNELS: &[Kernel] = &[").ok();
    let mut index = 0usize;
    for p in &perms {
        let src = match std::fs::read_to_string(&p.source) {
            Ok(s) => s,
            Err(e) => {
                errors.push(format!("{} ({}): {e}", p.source.display(), p.name));
                continue;
            }
        };
        let opts = compile_options(p, &glsl);
        let file_name = p.source.display().to_string();
        match compiler.compile_into_spirv(
            &src,
            shaderc::ShaderKind::Compute,
            &file_name,
            "main",
            Some(&opts),
        ) {
            Err(e) => errors.push(format!("kernel `{}` ({}):\n{e}", p.name, file_name)),
            Ok(artifact) => {
                if artifact.get_num_warnings() > 0 {
                    errors.push(format!(
                        "kernel `{}`: warnings:\n{}",
                        p.name,
                        artifact.get_warning_messages()
                    ));
                }
                let words = artifact.as_binary();
                if let Err(e) = spirv_val(words) {
                    errors.push(format!("kernel `{}`: spirv-val: {e}", p.name));
                    continue;
                }
                let spv = out.join(format!("{}.spv", p.name));
                std::fs::write(&spv, artifact.as_binary_u8()).expect("write SPIR-V to OUT_DIR");
                let refl = match reflect(words) {
                    Ok(r) => r,
                    Err(e) => {
                        errors.push(format!("kernel `{}`: reflection failed: {e}", p.name));
                        continue;
                    }
                };
                table_entry(&mut table, p, &root, &spv, &refl);
                writeln!(
                    consts,
                    "    pub const {}: &Kernel = &super::KERNELS[{index}];",
                    p.name.to_uppercase()
                )
                .ok();
                index += 1;
            }
        }
    }
    writeln!(table, "];\n\n/// One constant per kernel permutation, named after it.\npub mod k {{\n    use super::Kernel;\n{consts}}}").ok();
    if !errors.is_empty() {
        eprintln!(
            "{} shader error(s):\n\n{}",
            errors.len(),
            errors.join("\n\n")
        );
        panic!("{} shader error(s); see above", errors.len());
    }
    std::fs::write(out.join("kernels.rs"), table).expect("write kernel table");
}
