//! The fastest lavapipe a machine without a GPU can have, without replacing its driver: where
//! `.ci/install-deps` has prepared the newer Mesa (`.ci/mesa-next`: Debian's current packages
//! unpacked with their own loader and libc under `~/.cache/nerfpp-mesa-next`, or
//! `$NERFPP_MESA_NEXT`), and the system's Vulkan shows no GPU and no lavapipe new enough for the
//! layered MLP (Mesa ≥ 26), `nerfpp` runs itself again through that Mesa's dynamic loader.
//! `NERFPP_LAVAPIPE=system` keeps the system's driver; an explicit `VK_ICD_FILENAMES` or
//! `VK_DRIVER_FILES` is the user's choice and is kept too. `info`, `bench`, `render.json` and
//! `train.json` name the driver that ran.

use nerfpp::gpu::NewerMesa;

/// Set in the environment of the process run through the newer Mesa (so it does not try again).
const ACTIVE: &str = "NERFPP_LAVAPIPE_ACTIVE";

/// Why the system's driver stays, or None where the newer lavapipe should run.
fn reason_to_stay() -> Option<String> {
    match std::env::var("NERFPP_LAVAPIPE").as_deref() {
        Ok("system") => return Some("NERFPP_LAVAPIPE=system".into()),
        Ok("") | Ok("newest") | Err(_) => {}
        Ok(other) => {
            return Some(format!(
                "NERFPP_LAVAPIPE=`{other}` is neither `newest` nor `system`"
            ))
        }
    }
    if std::env::var_os(ACTIVE).is_some() {
        return Some("already on the newer lavapipe".into());
    }
    for v in ["VK_ICD_FILENAMES", "VK_DRIVER_FILES"] {
        if std::env::var_os(v).is_some_and(|s| !s.is_empty()) {
            return Some(format!("{v} chooses the driver"));
        }
    }
    if let Ok(devices) = nerfpp::gpu::list_devices() {
        if let Some(d) = devices.iter().find(|d| d.kind != "CPU") {
            return Some(format!("the system has a GPU ({})", d.name));
        }
        if let Some(d) = devices
            .iter()
            .find(|d| nerfpp::nerf::MlpChoice::Auto.layered(d))
        {
            return Some(format!("the system's {} is current", d.driver));
        }
    }
    None
}

/// Runs this command again on the newer lavapipe where that is the fastest driver here (see
/// the module's docs); returns where it stays (nothing prepared, a GPU, a choice, or a failed
/// exec, which is logged).
pub fn run_on_newest() {
    let Some(p) = NewerMesa::prepared() else {
        return;
    };
    if let Some(why) = reason_to_stay() {
        log::info!("lavapipe: the system's driver ({why})");
        return;
    }
    let Ok(exe) = std::env::current_exe() else {
        return;
    };
    use std::os::unix::process::CommandExt as _;
    let err = p
        .command(&exe)
        .args(std::env::args_os().skip(1))
        .env(ACTIVE, "1")
        .exec();
    log::warn!(
        "lavapipe: could not run on the newer Mesa in {} ({err}); the system's driver instead",
        p.lib.display()
    );
}
