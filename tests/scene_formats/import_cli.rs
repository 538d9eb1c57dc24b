//! `nerfpp import` end to end: downscaling, `scene.json`, and captures that are not
//! normalised already.

use super::*;

#[test]
fn import_cli_downscales_and_writes_scene_json() {
    let root = tmp("cli");
    scene(&root.join("synth"));
    let out = root.join("out");
    succeeds(nerfpp_cmd().args([
        "import",
        root.join("synth").to_str().expect("utf8"),
        "--out",
        out.to_str().expect("utf8"),
        "--downscale",
        "2",
        "--normalize",
    ]));
    let ds = formats::read(&out, Format::Nerfpp, &ReadOptions::default()).expect("reads");
    let v = &ds.splits["train"][0];
    assert_eq!((v.width, v.height), (8, 6), "downscaled by 2");
    assert!(
        (v.intrinsics[0][0] - 0.75 * 16.0 / 2.0).abs() < 1e-9,
        "focal scaled alike"
    );
    assert_eq!(
        image::image_dimensions(v.image.as_ref().expect("image")).expect("png"),
        (8, 6)
    );
    let sj: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("scene.json")).expect("scene.json"))
            .expect("json");
    assert_eq!(sj["provenance"]["format"], "nerfpp");
    assert!(sj["transform"]["scale"].as_f64().expect("scale") > 0.0);
    let st = nerfpp_cmd()
        .args(["inspect", out.to_str().expect("utf8")])
        .output()
        .expect("runs");
    assert!(
        st.status.success() && String::from_utf8_lossy(&st.stdout).contains("train"),
        "{}",
        String::from_utf8_lossy(&st.stderr)
    );
    assert!(out.join("cameras.png").is_file(), "camera plot written");
    succeeds(nerfpp_cmd().args([
        "path",
        "orbit",
        "--data",
        out.to_str().expect("utf8"),
        "--out",
        root.join("path").to_str().expect("utf8"),
        "--frames",
        "10",
    ]));
    let p = formats::read(&root.join("path"), Format::Nerfpp, &ReadOptions::default())
        .expect("path reads");
    assert_eq!(p.splits["camera_path"].len(), 10);
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn import_normalises_captures_that_are_not_normalised_already() {
    let root = tmp("normalise");
    let ds = scene(&root.join("synth"));
    // The same cameras four times farther out: outside the unit sphere, as a COLMAP or Blender
    // capture usually is.
    let far: Vec<View> = ring(&ds)
        .into_iter()
        .map(|mut v| {
            for r in 0..3 {
                v.c2w[r][3] *= 4.0;
            }
            v
        })
        .collect();
    let fixtures = common::formats::write_formats(&root, &far);
    for fx in fixtures.iter().filter(|f| f.name != "camdict") {
        let out = root.join(format!("out-{}", fx.name.replace(' ', "_")));
        let run = |extra: &[&str]| {
            let _ = std::fs::remove_dir_all(&out);
            nerfpp_cmd()
                .arg("import")
                .arg(&fx.dir)
                .arg("--out")
                .arg(&out)
                .args(extra)
                .output()
                .expect("runs")
        };
        let st = run(&[]);
        assert!(
            st.status.success(),
            "{}: import normalises by default: {}",
            fx.name,
            String::from_utf8_lossy(&st.stderr)
        );
        let got = formats::read(&out, Format::Nerfpp, &ReadOptions::default()).expect("reads");
        got.check_inside_sphere()
            .expect("normalised into the unit sphere");
        let st = run(&["--no-normalize"]);
        let err = String::from_utf8_lossy(&st.stderr);
        assert!(
            !st.status.success() && err.contains("outside the unit sphere"),
            "{}: --no-normalize keeps the frame: {err}",
            fx.name
        );
    }
    // cam_dict_norm.json is normalised already: kept as it is unless --normalize is given.
    let cd = fixtures
        .iter()
        .find(|f| f.name == "camdict")
        .expect("camdict");
    let st = nerfpp_cmd()
        .arg("import")
        .arg(&cd.dir)
        .arg("--out")
        .arg(root.join("out-camdict"))
        .output()
        .expect("runs");
    assert!(
        !st.status.success(),
        "cam_dict_norm is not renormalised silently"
    );
    let _ = std::fs::remove_dir_all(&root);
}
