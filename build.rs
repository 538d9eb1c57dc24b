//! Compiles every kernel permutation in `glsl/` to SPIR-V with shaderc and reflects each module
//! into `OUT_DIR/kernels.rs`: bindings (set, binding, name, kind, readonly), push-constant size,
//! local size and the member offsets of every named struct (checked against the Rust ABI structs
//! by `tests/abi_layout.rs`). All compile errors are reported together. The Rust twins of the
//! ABI headers (`glsl/abi/*.glsl`) are generated from them into `OUT_DIR/abi_*.rs` (build/abi.rs).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

#[path = "build/abi.rs"]
mod abi;
#[path = "build/compiler.rs"]
mod compiler;
#[path = "build/pinned.rs"]
mod pinned;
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

/// The options [`compile_options`] sets, in words (what a pinned kernel records).
fn options_words(optimize: bool) -> String {
    let level = if optimize { "performance" } else { "zero" };
    format!("vulkan1.3 spirv1.6 {level} werror debug-info")
}

/// Kernels an older shaderc may not know the extension of: pinned from the source build.
const PINNED_EXTENSION: &str = "GL_KHR_cooperative_matrix";

/// A permutation's defines as `NAME` / `NAME=VALUE` words.
fn define_words(p: &Permutation) -> String {
    p.defines
        .iter()
        .map(|(k, v)| match v {
            Some(v) => format!("{k}={v}"),
            None => k.clone(),
        })
        .collect::<Vec<_>>()
        .join(" ")
}

/// shaderc's options for permutation `p`: Vulkan 1.3, SPIR-V 1.6, optimised, warnings as
/// errors, debug names (reflection reads them), its defines, includes from `glsl` (each
/// recorded in `included`, relative to `glsl`).
fn compile_options(
    p: &Permutation,
    glsl: &Path,
    included: std::sync::Arc<std::sync::Mutex<Vec<String>>>,
    optimize: bool,
) -> shaderc::CompileOptions<'static> {
    let mut opts = shaderc::CompileOptions::new().expect("shaderc options");
    opts.set_target_env(
        shaderc::TargetEnv::Vulkan,
        shaderc::EnvVersion::Vulkan1_3 as u32,
    );
    opts.set_target_spirv(shaderc::SpirvVersion::V1_6);
    opts.set_source_language(shaderc::SourceLanguage::GLSL);
    opts.set_optimization_level(if optimize {
        shaderc::OptimizationLevel::Performance
    } else {
        shaderc::OptimizationLevel::Zero
    });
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
                if let Ok(rel) = c.canonicalize().map(|c| {
                    let root = glsl_root
                        .canonicalize()
                        .unwrap_or_else(|_| glsl_root.clone());
                    c.strip_prefix(&root).map(|r| r.display().to_string())
                }) {
                    let rel = rel.unwrap_or_else(|_| c.display().to_string());
                    let mut inc = included.lock().expect("include list");
                    if !inc.contains(&rel) {
                        inc.push(rel);
                    }
                }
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

/// Kernel `p`'s SPIR-V, validated, and whether it is the pinned one (`build/pinned.rs`): what
/// `compiler` makes of it, or, where this shaderc predates [`PINNED_EXTENSION`], the SPIR-V
/// pinned from the sources as they are. With `pin`, a kernel that needs the extension is
/// pinned anew; without, its pin is checked to follow the sources.
fn spirv_of(
    compiler: &shaderc::Compiler,
    p: &Permutation,
    root: &Path,
    glsl: &Path,
    origin: &str,
    (pin, optimize): (bool, bool),
) -> Result<(Vec<u8>, bool), String> {
    let src = std::fs::read_to_string(&p.source)
        .map_err(|e| format!("{} ({}): {e}", p.source.display(), p.name))?;
    let included = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
    let opts = compile_options(p, glsl, included.clone(), optimize);
    let file_name = p.source.display().to_string();
    let pins = src.contains(PINNED_EXTENSION);
    let artifact = match compiler.compile_into_spirv(
        &src,
        shaderc::ShaderKind::Compute,
        &file_name,
        "main",
        Some(&opts),
    ) {
        Err(e) if pins && pinned::is_unsupported_extension(&e.to_string()) => {
            // It was validated when pinned (this shaderc's validator may not know the
            // extension either).
            return pinned::load(root, glsl, &p.name)
                .map(|bytes| (bytes, true))
                .map_err(|why| {
                    format!(
                        "kernel `{}` ({file_name}): {origin} does not support {PINNED_EXTENSION} ({e}), and {why}",
                        p.name
                    )
                });
        }
        Err(e) => return Err(format!("kernel `{}` ({}):\n{e}", p.name, file_name)),
        Ok(a) => a,
    };
    if artifact.get_num_warnings() > 0 {
        return Err(format!(
            "kernel `{}`: warnings:\n{}",
            p.name,
            artifact.get_warning_messages()
        ));
    }
    let bytes = if optimize {
        artifact.as_binary_u8().to_vec()
    } else {
        compiler::optimise_unfused(artifact.as_binary_u8())
            .map_err(|e| format!("kernel `{}`: {e}", p.name))?
    };
    let bytes = compiler::local_size_literal(&bytes);
    compiler::spirv_val(&compiler::words(&bytes))
        .map_err(|e| format!("kernel `{}`: spirv-val: {e}", p.name))?;
    if pins && pin {
        let rel_source = p
            .source
            .strip_prefix(glsl)
            .unwrap_or(&p.source)
            .display()
            .to_string();
        let inputs = pinned::Inputs {
            files: std::iter::once(rel_source)
                .chain(included.lock().expect("include list").iter().cloned())
                .collect(),
            settings: format!(
                "defines [{}] options [{}]",
                define_words(p),
                options_words(optimize)
            ),
        };
        pinned::save(root, glsl, &p.name, &bytes, &inputs)
            .map_err(|e| format!("kernel `{}`: cannot pin: {e}", p.name))?;
    } else if pins {
        // The pin an older shaderc builds from must follow the sources.
        pinned::load(root, glsl, &p.name).map_err(|why| format!("kernel `{}`: its SPIR-V pinned for shaderc without {PINNED_EXTENSION} is out of date: {why}", p.name))?;
    }
    Ok((bytes, false))
}

/// The commit the crate is built from, as `NERFPP_COMMIT` (benchmark reports state it); none
/// outside a git checkout. The build runs again when the checkout's HEAD moves.
fn commit(root: &Path) {
    let git = root.join(".git");
    if let Ok(head) = std::fs::read_to_string(git.join("HEAD")) {
        println!("cargo:rerun-if-changed={}", git.join("HEAD").display());
        if let Some(r) = head.trim().strip_prefix("ref: ") {
            // A missing file would run the build every time: a packed ref lives in packed-refs.
            let loose = git.join(r);
            let file = if loose.is_file() {
                loose
            } else {
                git.join("packed-refs")
            };
            if file.is_file() {
                println!("cargo:rerun-if-changed={}", file.display());
            }
        }
    }
    let out = std::process::Command::new("git")
        .args(["rev-parse", "--short=12", "HEAD"])
        .current_dir(root)
        .output();
    if let Some(o) = out.ok().filter(|o| o.status.success()) {
        let c = String::from_utf8_lossy(&o.stdout).trim().to_string();
        if !c.is_empty() {
            println!("cargo:rustc-env=NERFPP_COMMIT={c}");
        }
    }
}

fn main() {
    let root =
        PathBuf::from(std::env::var("CARGO_MANIFEST_DIR").expect("cargo sets CARGO_MANIFEST_DIR"));
    let glsl = root.join("glsl");
    let out = PathBuf::from(std::env::var("OUT_DIR").expect("cargo sets OUT_DIR"));
    println!("cargo:rerun-if-changed=glsl");
    commit(&root);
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
    let optimize = !compiler::optimiser_fuses(&compiler);
    let origin = compiler::shaderc_origin();
    let pin = std::env::var_os("NERFPP_PIN_SPIRV").is_some();
    let mut from_pins: Vec<String> = Vec::new();
    let mut table = String::new();
    let mut consts = String::new();
    writeln!(table, "pub static KERNELS: &[Kernel] = &[").ok();
    let mut index = 0usize;
    for p in &perms {
        let (bytes, pinned) = match spirv_of(&compiler, p, &root, &glsl, &origin, (pin, optimize)) {
            Ok(x) => x,
            Err(e) => {
                errors.push(e);
                continue;
            }
        };
        let words = compiler::words(&bytes);
        let spv = out.join(format!("{}.spv", p.name));
        std::fs::write(&spv, &bytes).expect("write SPIR-V to OUT_DIR");
        let refl = match reflect(&words) {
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
        if pinned {
            from_pins.push(p.name.clone());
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
    let unoptimised = if optimize {
        ""
    } else {
        ", optimised by spirv-opt less `simplify-instructions` (this shaderc's optimiser fuses a * b + c into fma, which would change the float32 rounding the kernels follow)"
    };
    let pinned_words = if from_pins.is_empty() {
        String::new()
    } else {
        format!(
            "; {} taken as pinned in build/pinned/ ({}: this shaderc lacks {PINNED_EXTENSION}; their sources are unchanged since they were pinned)",
            from_pins.len(),
            from_pins.join(", ")
        )
    };
    println!(
        "cargo:warning=nerfpp: {} kernels compiled with {origin}{unoptimised}{pinned_words}",
        index - from_pins.len()
    );
    println!("cargo:rerun-if-env-changed=NERFPP_PIN_SPIRV");
    println!("cargo:rerun-if-changed=build/pinned");
}
