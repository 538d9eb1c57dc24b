//! Compiles every kernel permutation in `glsl/` to SPIR-V with shaderc and reflects each module
//! into `OUT_DIR/kernels.rs`: bindings (set, binding, name, kind, readonly), push-constant size,
//! local size and the member offsets of every named struct (checked against the Rust ABI structs
//! by `tests/abi_layout.rs`). All compile errors are reported together. The Rust twins of the
//! ABI headers (`glsl/abi/*.glsl`) are generated from them into `OUT_DIR/abi_*.rs` (build/abi.rs).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

#[path = "build/abi.rs"]
mod abi;
#[path = "build/reflect.rs"]
mod reflect;
use reflect::{reflect, Reflection};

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
    // The Rust twins of the ABI headers (src/abi/*.rs include them).
    for f in files
        .iter()
        .filter(|f| f.parent() == Some(&glsl.join("abi")))
    {
        let stem = f
            .file_stem()
            .and_then(|s| s.to_str())
            .expect("a header name");
        let rel = format!("glsl/abi/{stem}.glsl");
        let src = std::fs::read_to_string(f).unwrap_or_else(|e| panic!("{rel}: {e}"));
        let rust = abi::generate(&src, &rel).unwrap_or_else(|e| panic!("{e}"));
        std::fs::write(out.join(format!("abi_{stem}.rs")), rust).expect("write the ABI twin");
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
