//! The shaderc this build links: which one it is ([`shaderc_origin`]), whether its optimiser
//! rewrites float arithmetic ([`optimiser_fuses`]; then the kernels go through the same passes
//! less the rewriting one, [`optimise_unfused`]), what its older glslang writes differently
//! ([`local_size_literal`]), and the SPIR-V validator every kernel passes ([`spirv_val`]).
use std::path::Path;

// The SPIR-V validator of the SPIRV-Tools that libshaderc_combined links into this build script
// (libspirv.h's C API): every kernel is validated for Vulkan 1.3.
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
pub fn spirv_val(words: &[u32]) -> Result<(), String> {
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

/// Whether `compiler`'s optimiser fuses an unmarked `a * b + c` into `fma` (the SPIRV-Tools of
/// Debian 12's shaderc does; later ones do not): one rounding instead of two, which the kernels
/// that follow the official code's float32 arithmetic must not get. Such a shaderc compiles
/// the kernels without its optimiser (the driver optimises them anyway).
pub fn optimiser_fuses(compiler: &shaderc::Compiler) -> bool {
    const PROBE: &str = "#version 460\nlayout(local_size_x = 1) in;\nlayout(std430, binding = 0) buffer B { float d[]; };\nvoid main() { d[3] = d[0] * d[1] + d[2]; }\n";
    const OP_EXT_INST: u32 = 12;
    const GLSL_FMA: u32 = 50;
    let mut opts = shaderc::CompileOptions::new().expect("shaderc options");
    opts.set_target_env(
        shaderc::TargetEnv::Vulkan,
        shaderc::EnvVersion::Vulkan1_3 as u32,
    );
    opts.set_optimization_level(shaderc::OptimizationLevel::Performance);
    let Ok(a) = compiler.compile_into_spirv(
        PROBE,
        shaderc::ShaderKind::Compute,
        "probe.comp",
        "main",
        Some(&opts),
    ) else {
        return false;
    };
    let w = a.as_binary();
    let mut i = 5;
    while i < w.len() {
        let (len, op) = ((w[i] >> 16) as usize, w[i] & 0xffff);
        if len == 0 {
            break;
        }
        if op == OP_EXT_INST && w.get(i + 4) == Some(&GLSL_FMA) {
            return true;
        }
        i += len;
    }
    false
}

/// Which shaderc this build links, in words (the build output says it).
pub fn shaderc_origin() -> String {
    if std::env::var_os("CARGO_FEATURE_SHADERC_SOURCE").is_some() {
        return "shaderc built from source (--features shaderc-source)".into();
    }
    if let Ok(dir) = std::env::var("SHADERC_LIB_DIR") {
        // .cargo/config.toml points here; .ci/install-deps prepares it (.ci/system-shaderc).
        let dir = Path::new(&dir);
        if !dir.join("libshaderc_combined.a").is_file() {
            return format!("shaderc built from source (no system shaderc prepared in {}: `bash .ci/install-deps` prepares it from libshaderc-dev and saves this ten-minute step)", dir.display());
        }
        return std::fs::read_to_string(dir.join("ORIGIN"))
            .map(|s| s.trim().to_string())
            .unwrap_or_else(|_| format!("the shaderc library in {}", dir.display()));
    }
    let v = std::process::Command::new("pkg-config")
        .args(["--modversion", "shaderc"])
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string());
    match v {
        Some(v) => format!("the system libshaderc {v}"),
        None => "shaderc built from source (no system libshaderc found; `apt-get install libshaderc-dev` saves this ten-minute step)".into(),
    }
}

/// The optimiser's performance passes (`spirv-opt -O` of SPIRV-Tools 2023.1) without
/// `simplify-instructions`, which fuses `a * b + c` into `fma` there.
pub const UNFUSED_PASSES: &str = "wrap-opkill eliminate-dead-branches merge-return inline-entry-points-exhaustive eliminate-dead-functions eliminate-dead-code-aggressive private-to-local eliminate-local-single-block eliminate-local-single-store eliminate-dead-code-aggressive scalar-replacement=100 convert-local-access-chains eliminate-local-single-block eliminate-local-single-store eliminate-dead-code-aggressive ssa-rewrite eliminate-dead-code-aggressive ccp eliminate-dead-code-aggressive loop-unroll eliminate-dead-branches redundancy-elimination combine-access-chains scalar-replacement=100 convert-local-access-chains eliminate-local-single-block eliminate-local-single-store eliminate-dead-code-aggressive ssa-rewrite eliminate-dead-code-aggressive vector-dce eliminate-dead-inserts eliminate-dead-branches if-conversion copy-propagate-arrays reduce-load-size eliminate-dead-code-aggressive merge-blocks redundancy-elimination eliminate-dead-branches merge-blocks";

/// `OpExecutionModeId LocalSizeId` (glslang 12 for SPIR-V 1.6, which needs maintenance4) as
/// the `OpExecutionMode LocalSize` of the constants' values that newer glslang emits.
pub fn local_size_literal(bytes: &[u8]) -> Vec<u8> {
    const OP_CONSTANT: u32 = 43;
    const OP_EXECUTION_MODE: u32 = 16;
    const OP_EXECUTION_MODE_ID: u32 = 331;
    const LOCAL_SIZE: u32 = 17;
    const LOCAL_SIZE_ID: u32 = 38;
    let w = words(bytes);
    let mut consts = std::collections::HashMap::new();
    let mut i = 5;
    while i < w.len() {
        let (len, op) = ((w[i] >> 16) as usize, w[i] & 0xffff);
        if len == 0 {
            break;
        }
        if op == OP_CONSTANT && len == 4 {
            consts.insert(w[i + 2], w[i + 3]);
        }
        i += len;
    }
    let mut out = w[..5.min(w.len())].to_vec();
    let mut i = 5;
    while i < w.len() {
        let (len, op) = ((w[i] >> 16) as usize, w[i] & 0xffff);
        if len == 0 {
            break;
        }
        let ins = &w[i..(i + len).min(w.len())];
        let sizes: Option<Vec<u32>> =
            (op == OP_EXECUTION_MODE_ID && len == 6 && ins[2] == LOCAL_SIZE_ID)
                .then(|| ins[3..6].iter().map(|id| consts.get(id).copied()).collect())
                .flatten();
        match sizes {
            Some(v) => out.extend([
                (6 << 16) | OP_EXECUTION_MODE,
                ins[1],
                LOCAL_SIZE,
                v[0],
                v[1],
                v[2],
            ]),
            None => out.extend_from_slice(ins),
        }
        i += len;
    }
    out.iter().flat_map(|x| x.to_le_bytes()).collect()
}

/// `spv` through the optimiser with [`UNFUSED_PASSES`] (for a shaderc whose own optimiser
/// fuses, [`optimiser_fuses`]): the `spirv-opt` of the same SPIRV-Tools (Debian's
/// `spirv-tools`; its C API of that version has no optimiser entry points).
pub fn optimise_unfused(spv: &[u8]) -> Result<Vec<u8>, String> {
    use std::io::Write;
    let mut args: Vec<String> = UNFUSED_PASSES
        .split(' ')
        .map(|p| format!("--{p}"))
        .collect();
    args.extend(["-".into(), "-o".into(), "-".into()]);
    let mut child = std::process::Command::new("spirv-opt")
        .args(&args)
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .map_err(|e| format!("spirv-opt (Debian/Ubuntu: spirv-tools; `bash .ci/install-deps` installs it) could not be run: {e}"))?;
    let mut stdin = child.stdin.take().expect("piped stdin");
    let input = spv.to_vec();
    // Written from a thread so that a large module cannot fill both pipes.
    let writer = std::thread::spawn(move || stdin.write_all(&input));
    let out = child
        .wait_with_output()
        .map_err(|e| format!("spirv-opt: {e}"))?;
    writer
        .join()
        .map_err(|_| "spirv-opt: the writer panicked".to_string())?
        .map_err(|e| format!("spirv-opt: {e}"))?;
    if !out.status.success() {
        return Err(format!(
            "spirv-opt: {}",
            String::from_utf8_lossy(&out.stderr)
        ));
    }
    Ok(out.stdout)
}

/// SPIR-V bytes as words.
pub fn words(bytes: &[u8]) -> Vec<u32> {
    bytes
        .chunks_exact(4)
        .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect()
}
