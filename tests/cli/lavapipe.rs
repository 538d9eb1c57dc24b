//! The CLI on the fastest lavapipe: where the newer Mesa is prepared (`.ci/install-deps` does
//! it, `.ci/mesa-next`) and the system's Vulkan has no GPU, `nerfpp` runs itself on that Mesa by
//! default; `NERFPP_LAVAPIPE=system` and an explicit `VK_ICD_FILENAMES` keep the system's.

use super::common::*;

/// The driver line of `nerfpp info` under `env` (name, value; value None: removed).
fn info_driver(env: &[(&str, Option<&str>)]) -> String {
    let mut c = nerfpp_cmd();
    for (k, v) in env {
        match v {
            Some(v) => c.env(k, v),
            None => c.env_remove(k),
        };
    }
    let out = succeeds(c.arg("info"));
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    text.lines()
        .find(|l| l.contains("Mesa"))
        .unwrap_or_else(|| panic!("no driver line in `nerfpp info`:\n{text}"))
        .to_string()
}

#[test]
fn info_runs_on_the_newest_prepared_lavapipe() {
    let Some(ctx) = gpu() else { return };
    if nerfpp::gpu::NewerMesa::prepared().is_none() {
        skip(
            "NERFPP_REQUIRE_GPU",
            "the newer lavapipe is not prepared (.ci/install-deps prepares it)",
        );
        return;
    }
    if std::env::var_os("NERFPP_TEST_WRAPPER").is_some() || ctx.info().kind != "CPU" {
        // Under the wrapper the driver is chosen already; on a GPU the system's stays.
        let d = info_driver(&[("NERFPP_LAVAPIPE", None)]);
        assert!(!d.is_empty());
        return;
    }
    let system = info_driver(&[("NERFPP_LAVAPIPE", Some("system"))]);
    let newest = info_driver(&[("NERFPP_LAVAPIPE", None)]);
    let major = |l: &str| nerfpp::gpu::mesa_major(l).expect("a Mesa version");
    if nerfpp::nerf::MlpChoice::Auto.layered(ctx.info()) {
        // The system's lavapipe is current: it stays.
        assert_eq!(newest, system);
        return;
    }
    assert!(
        major(&newest) >= 26 && major(&newest) > major(&system),
        "by default `{newest}`, with NERFPP_LAVAPIPE=system `{system}`"
    );
    // An explicit driver choice is kept.
    let icd = std::env::var("VK_ICD_FILENAMES").ok();
    let chosen = info_driver(&[
        ("NERFPP_LAVAPIPE", None),
        (
            "VK_ICD_FILENAMES",
            Some(
                icd.as_deref()
                    .unwrap_or("/usr/share/vulkan/icd.d/lvp_icd.json"),
            ),
        ),
    ]);
    assert_eq!(major(&chosen), major(&system), "{chosen}");
}
