//! Kernels the shaderc at hand cannot compile, taken from SPIR-V pinned in `build/pinned/`.
//!
//! The system shaderc of Debian 12 (libshaderc 2023.2 over glslang 12) predates
//! `GL_KHR_cooperative_matrix`, which the cooperative-matrix kernels need; building glslang from
//! source for them alone would cost the ten minutes the system library saves. So each such
//! kernel's SPIR-V, as the source build compiles (and validates) it, is kept in
//! `build/pinned/NAME.spv`, with `NAME.json` naming every input it was compiled from (the
//! kernel's source, the headers it included, its defines and the compile options) and their
//! SHA-256. A build whose shaderc rejects the kernel uses the pinned SPIR-V only if those inputs
//! are unchanged; otherwise the build fails, saying how to pin again
//! (`NERFPP_PIN_SPIRV=1 cargo build --features shaderc-source`). A shaderc that compiles the
//! kernel compiles it as every other kernel: nothing pinned is used.

use std::path::{Path, PathBuf};

/// Why a kernel falls back to its pin: the compiler at hand does not know an extension.
pub fn is_unsupported_extension(error: &str) -> bool {
    error.contains("extension not supported")
}

/// What a pin was compiled from (`build/pinned/NAME.json`).
pub struct Inputs {
    /// Files under `glsl/` (the kernel's source first, then its includes), relative.
    pub files: Vec<String>,
    /// The kernel's defines and the compile options, in words.
    pub settings: String,
}

impl Inputs {
    fn sha256(&self, glsl: &Path) -> Result<String, String> {
        use sha2::Digest as _;
        let mut h = sha2::Sha256::new();
        h.update(self.settings.as_bytes());
        for f in &self.files {
            let text = std::fs::read(glsl.join(f)).map_err(|e| format!("glsl/{f}: {e}"))?;
            h.update(f.as_bytes());
            h.update((text.len() as u64).to_le_bytes());
            h.update(&text);
        }
        Ok(h.finalize().iter().map(|b| format!("{b:02x}")).collect())
    }

    fn to_json(&self, sha: &str) -> String {
        let v =
            serde_json::json!({ "files": self.files, "settings": self.settings, "sha256": sha });
        serde_json::to_string_pretty(&v).expect("a JSON value") + "\n"
    }

    fn from_json(text: &str) -> Option<(Self, String)> {
        let v: serde_json::Value = serde_json::from_str(text).ok()?;
        let files = v["files"]
            .as_array()?
            .iter()
            .map(|f| f.as_str().map(str::to_string))
            .collect::<Option<Vec<_>>>()?;
        let settings = v["settings"].as_str()?.to_string();
        Some((Self { files, settings }, v["sha256"].as_str()?.to_string()))
    }
}

fn pin_paths(root: &Path, name: &str) -> (PathBuf, PathBuf) {
    let dir = root.join("build/pinned");
    (
        dir.join(format!("{name}.spv")),
        dir.join(format!("{name}.json")),
    )
}

/// The pinned SPIR-V of kernel `name`, if its inputs are the ones it was compiled from.
pub fn load(root: &Path, glsl: &Path, name: &str) -> Result<Vec<u8>, String> {
    let (spv, json) = pin_paths(root, name);
    let regenerate = "pin it again with a shaderc that compiles it: NERFPP_PIN_SPIRV=1 cargo build --features shaderc-source (or build with --features shaderc-source)";
    let text = std::fs::read_to_string(&json)
        .map_err(|e| format!("no pinned SPIR-V ({}: {e}); {regenerate}", json.display()))?;
    let (inputs, want) = Inputs::from_json(&text)
        .ok_or_else(|| format!("{}: not a pin record; {regenerate}", json.display()))?;
    let have = inputs.sha256(glsl)?;
    if have != want {
        return Err(format!(
            "the pinned SPIR-V ({}) was compiled from other sources than glsl/ holds now ({}); {regenerate}",
            spv.display(),
            inputs.files.join(", ")
        ));
    }
    std::fs::read(&spv).map_err(|e| format!("{}: {e}; {regenerate}", spv.display()))
}

/// Pins kernel `name`'s SPIR-V, compiled from `inputs` (`NERFPP_PIN_SPIRV=1`).
pub fn save(
    root: &Path,
    glsl: &Path,
    name: &str,
    spirv: &[u8],
    inputs: &Inputs,
) -> Result<(), String> {
    let (spv, json) = pin_paths(root, name);
    std::fs::create_dir_all(spv.parent().expect("a folder")).map_err(|e| e.to_string())?;
    let sha = inputs.sha256(glsl)?;
    std::fs::write(&spv, spirv).map_err(|e| format!("{}: {e}", spv.display()))?;
    std::fs::write(&json, inputs.to_json(&sha)).map_err(|e| format!("{}: {e}", json.display()))
}
