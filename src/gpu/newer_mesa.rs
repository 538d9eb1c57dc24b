//! The newer Mesa a machine without a current one can run on without replacing its driver:
//! Debian's current lavapipe, loader and validation layer, unpacked with their own libc by
//! `.ci/mesa-next` (which `.ci/install-deps` runs) under `$NERFPP_MESA_NEXT`, by default
//! `~/.cache/nerfpp-mesa-next`. This module is where the rest of nerfpp finds that tree: its
//! `ready` marker (written last, holding the pin it was made from), the dynamic loader and
//! libraries, the ICD file pointed at them, and the layers.

use std::path::{Path, PathBuf};
use std::process::Command;

/// A prepared tree of the newer Mesa.
#[derive(Clone, Debug)]
pub struct NewerMesa {
    /// The libraries, its dynamic loader among them.
    pub lib: PathBuf,
    /// The ICD file naming its lavapipe.
    pub icd: PathBuf,
    /// Its explicit layers (the validation layer).
    pub layers: PathBuf,
}

impl NewerMesa {
    /// The folder the tree is unpacked into: `$NERFPP_MESA_NEXT`, else
    /// `~/.cache/nerfpp-mesa-next`.
    pub fn dir_from_env() -> Option<PathBuf> {
        match std::env::var_os("NERFPP_MESA_NEXT").filter(|d| !d.is_empty()) {
            Some(d) => Some(PathBuf::from(d)),
            None => Some(PathBuf::from(std::env::var_os("HOME")?).join(".cache/nerfpp-mesa-next")),
        }
    }

    /// The tree in [`Self::dir_from_env`], where it is prepared whole.
    pub fn prepared() -> Option<Self> {
        let dir = Self::dir_from_env()?;
        std::fs::metadata(dir.join("ready")).ok()?;
        let root = dir.join("root");
        let m = NewerMesa {
            lib: root.join("usr/lib/x86_64-linux-gnu"),
            icd: dir.join("lvp_icd.json"),
            layers: root.join("usr/share/vulkan/explicit_layer.d"),
        };
        (m.loader().is_file() && m.icd.is_file()).then_some(m)
    }

    fn loader(&self) -> PathBuf {
        self.lib.join("ld-linux-x86-64.so.2")
    }

    /// A command that runs the program `exe` on this Mesa: through its dynamic loader and
    /// libraries, with its lavapipe as the only driver and its layers.
    pub fn command(&self, exe: &Path) -> Command {
        let mut c = Command::new(self.loader());
        c.arg("--library-path")
            .arg(&self.lib)
            .arg(exe)
            .env("VK_DRIVER_FILES", &self.icd)
            .env("VK_ICD_FILENAMES", &self.icd)
            .env("VK_LAYER_PATH", &self.layers);
        c
    }
}

/// The major version in a driver string such as "llvmpipe Mesa 26.2.6-1 (LLVM 22.1.0)".
pub fn mesa_major(driver: &str) -> Option<u32> {
    let rest = &driver[driver.find("Mesa ")? + 5..];
    rest.split('.').next()?.parse().ok()
}
