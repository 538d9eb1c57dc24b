//! nerfstudio camera paths, split folders and video through `render --path`: per the viewer's
//! schema, round-tripped through the dataparser and scene transforms.

use super::*;

#[test]
fn nerfstudio_paths_split_folders_and_video() {
    if gpu().is_none() {
        return;
    }
    let root = tmp("nerfstudio");
    let data = root.join("scene");
    scene(&data);
    let model = fixture("nerfnet_tiny.safetensors");
    // One orbit written both ways; the split folder and the nerfstudio file render the same frames.
    let ours = root.join("orbit");
    let ns = root.join("orbit.json");
    for (out, fmt) in [(&ours, "nerfpp"), (&ns, "nerfstudio")] {
        run_ok(
            &refs(&os(&[
                &"path",
                &"orbit",
                &"--data",
                &data,
                &"--out",
                out,
                &"--frames",
                &"4",
                &"--format",
                &fmt,
                &"--fps",
                &"12",
            ])),
            &[],
        );
    }
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&ns).expect("json")).expect("json");
    assert_eq!(j["camera_type"], "perspective");
    assert_eq!(j["camera_path"].as_array().expect("frames").len(), 4);
    assert!(j["render_width"].as_u64().is_some() && j["fps"].as_f64() == Some(12.0));
    for f in j["camera_path"].as_array().expect("frames") {
        assert_eq!(f["camera_to_world"].as_array().expect("16").len(), 16);
        let fov = f["fov"].as_f64().expect("fov");
        assert!(fov > 0.0 && fov < 180.0);
    }
    let (a, b) = (root.join("a"), root.join("b"));
    for (path, out) in [(ours.join("camera_path"), &a), (ns.clone(), &b)] {
        run_ok(
            &refs(&os(&[
                &"render", &"--model", &model, &"--path", &path, &"--out", out,
            ])),
            &[],
        );
    }
    assert_eq!(files(&a), files(&b));
    assert_eq!(files(&a).len(), 4);
    for f in files(&a) {
        let (pa, pb) = (pixels(&a.join(&f)), pixels(&b.join(&f)));
        let worst = pa
            .iter()
            .zip(&pb)
            .map(|(x, y)| x.abs_diff(*y))
            .max()
            .unwrap_or(0);
        assert!(
            worst <= 1,
            "{f}: the same camera either way (max |Δ| {worst}/255)"
        );
    }
    // Video: while rendering (the nerfstudio file's own fps), and from a folder afterwards.
    let v = root.join("video");
    let out = run_ok(
        &refs(&os(&[
            &"render",
            &"--model",
            &model,
            &"--path",
            &ns,
            &"--out",
            &v,
            &"--video",
            &v.join("path.mp4"),
        ])),
        &[],
    );
    assert!(out.contains("at 12 fps"), "{out}");
    let v2 = root.join("again.mp4");
    run_ok(
        &refs(&os(&[&"video", &v, &"--out", &v2, &"--fps", &"30"])),
        &[],
    );
    for (file, fps) in [(v.join("path.mp4"), "12/1"), (v2.clone(), "30/1")] {
        assert_video(&file, 4, (16, 12), fps);
    }
    // Bad input: clear errors naming the file or flag.
    bad_paths_are_clear_errors(&root, &model, &j, &v, &ns);
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn nerfstudio_frames_round_trip_through_the_dataparser_and_scene_transforms() {
    use nerfpp::scene::nerfstudio::{camera_path_json, parse_camera_path, DataparserTransform};
    let root = tmp("nsframes");
    let data = root.join("scene");
    scene(&data);
    let ds = nerfpp::scene::formats::read(
        &data,
        nerfpp::scene::formats::Format::Auto,
        &Default::default(),
    )
    .expect("reads");
    let views = &ds.splits["camera_path"];
    let (c, s) = (0.6f64.cos(), 0.6f64.sin());
    let dp = DataparserTransform {
        transform: [[c, -s, 0.0, 0.3], [s, c, 0.0, -0.2], [0.0, 0.0, 1.0, 0.5]],
        scale: 0.4,
    };
    let j = camera_path_json(views, 24.0, Some(&dp));
    let back = parse_camera_path(&j, Path::new("p.json"), Some(&dp), None).expect("parses");
    for (a, b) in views.iter().zip(&back.views) {
        for r in 0..4 {
            for k in 0..4 {
                assert!(
                    (a.c2w[r][k] - b.c2w[r][k]).abs() < 1e-9,
                    "{:?} vs {:?}",
                    a.c2w,
                    b.c2w
                );
            }
        }
        assert!((a.intrinsics[1][1] - b.intrinsics[1][1]).abs() < 1e-9);
    }
    // The dataset's normalisation moves the centres on into the NeRF++ frame.
    let sim = nerfpp::scene::dataset::Similarity {
        translate: [0.1, -0.2, 0.3],
        scale: 0.5,
    };
    let moved = parse_camera_path(
        &camera_path_json(views, 24.0, None),
        Path::new("p.json"),
        None,
        Some(&sim),
    )
    .expect("parses");
    for (a, b) in views.iter().zip(&moved.views) {
        let want = sim.apply([a.c2w[0][3], a.c2w[1][3], a.c2w[2][3]]);
        for r in 0..3 {
            assert!((b.c2w[r][3] - want[r]).abs() < 1e-9);
        }
    }
    let _ = std::fs::remove_dir_all(&root);
}

/// A camera path as nerfstudio's viewer exports it (keyframes, crop and timing fields beside the
/// rendered `camera_path`), read per its schema: `camera_to_world` row-major in OpenGL axes,
/// vertical `fov` in degrees, focal = (H / 2) / tan(fov / 2).
#[test]
fn a_nerfstudio_viewer_export_reads_per_its_schema() {
    let text = r#"{
      "keyframes": [{"matrix": "[1,0,0,0,0,1,0,0,0,0,1,0,0,0,0,1]", "fov": 90, "aspect": 1.5, "properties": "[[\"FOV\",90]]"}],
      "camera_type": "perspective",
      "render_height": 12,
      "render_width": 18,
      "camera_path": [
        {"camera_to_world": [1,0,0,0.1, 0,1,0,0.2, 0,0,1,0.3, 0,0,0,1], "fov": 90, "aspect": 1.5},
        {"camera_to_world": [0,0,1,0, 0,1,0,0, -1,0,0,-0.2, 0,0,0,1], "fov": 60, "aspect": 1.5}
      ],
      "fps": 30,
      "seconds": 2,
      "smoothness_value": 0.5,
      "is_cycle": false,
      "crop": null
    }"#;
    let v: serde_json::Value = serde_json::from_str(text).expect("json");
    assert!(nerfpp::scene::nerfstudio::is_camera_path(&v));
    let p = nerfpp::scene::nerfstudio::parse_camera_path(&v, Path::new("export.json"), None, None)
        .expect("parses");
    assert_eq!(p.fps, Some(30.0));
    assert_eq!(p.views.len(), 2);
    let (a, b) = (&p.views[0], &p.views[1]);
    assert_eq!((a.width, a.height), (18, 12));
    // OpenGL identity = OpenCV camera with y and z flipped, at the given centre.
    let want_a = [
        [1.0, 0.0, 0.0, 0.1],
        [0.0, -1.0, 0.0, 0.2],
        [0.0, 0.0, -1.0, 0.3],
        [0.0, 0.0, 0.0, 1.0],
    ];
    assert_eq!(a.c2w, want_a);
    assert!((a.intrinsics[1][1] - 6.0).abs() < 1e-12 && (a.intrinsics[0][0] - 6.0).abs() < 1e-12);
    assert!((a.intrinsics[0][2] - 9.0).abs() < 1e-12 && (a.intrinsics[1][2] - 6.0).abs() < 1e-12);
    assert!((b.intrinsics[1][1] - 6.0 / (30f64.to_radians()).tan()).abs() < 1e-12);
    // The second camera looks along its OpenGL -z axis, world -x: its OpenCV z axis.
    assert_eq!([b.c2w[0][2], b.c2w[1][2], b.c2w[2][2]], [-1.0, 0.0, 0.0]);
}

/// `file` is an H.264 video of `frames` frames of `size` at `fps` (as ffprobe says it).
fn assert_video(file: &Path, frames: u32, size: (u64, u64), fps: &str) {
    let probe = std::process::Command::new("ffprobe")
        .args([
            "-v",
            "error",
            "-count_frames",
            "-select_streams",
            "v:0",
            "-show_entries",
            "stream=nb_read_frames,width,height,r_frame_rate,codec_name",
            "-of",
            "json",
        ])
        .arg(file)
        .output()
        .expect("ffprobe runs (installed by .ci/install-deps)");
    let p: serde_json::Value = serde_json::from_slice(&probe.stdout).expect("ffprobe json");
    let s = &p["streams"][0];
    assert_eq!(s["codec_name"], "h264", "{p}");
    assert_eq!(s["nb_read_frames"], frames.to_string(), "{p}");
    assert_eq!(
        (s["width"].as_u64(), s["height"].as_u64()),
        (Some(size.0), Some(size.1)),
        "{p}"
    );
    assert_eq!(s["r_frame_rate"], fps, "{p}");
}

/// Hostile edits of the nerfstudio path `j` (a sheared pose, impossible fields of view, a
/// fisheye camera), a bad frame rate, a missing ffmpeg and a sharded video: clear errors
/// naming the file or flag.
fn bad_paths_are_clear_errors(
    root: &Path,
    model: &Path,
    j: &serde_json::Value,
    v: &Path,
    ns: &Path,
) {
    let bad = |name: &str, edit: &dyn Fn(&mut serde_json::Value)| {
        let mut jj = j.clone();
        edit(&mut jj);
        let p = root.join(name);
        std::fs::write(&p, jj.to_string()).expect("write");
        run_err(
            &refs(&os(&[
                &"render",
                &"--model",
                &model,
                &"--path",
                &p,
                &"--out",
                &root.join("x"),
            ])),
            &[],
        )
    };
    let e = bad("shear.json", &|j| {
        j["camera_path"][1]["camera_to_world"][1] = serde_json::json!(0.7)
    });
    assert!(
        e.contains("shear.json") && e.contains("camera_path[1]") && e.contains("rigid"),
        "{e}"
    );
    for fov in [0.0, 180.0, -5.0] {
        let e = bad("fov.json", &|j| {
            j["camera_path"][0]["fov"] = serde_json::json!(fov)
        });
        assert!(e.contains("fov.json") && e.contains("fov"), "{e}");
    }
    let e = bad("fisheye.json", &|j| {
        j["camera_type"] = serde_json::json!("fisheye")
    });
    assert!(e.contains("fisheye"), "{e}");
    let e = run_err(
        &refs(&os(&[
            &"video",
            &v,
            &"--out",
            &root.join("z.mp4"),
            &"--fps",
            &"0",
        ])),
        &[],
    );
    assert!(e.contains("--fps 0: frames per second"), "{e}");
    let e = run_err(
        &refs(&os(&[&"video", &v, &"--out", &root.join("z.mp4")])),
        &[("NERFPP_FFMPEG", "/nonexistent/ffmpeg")],
    );
    assert!(e.contains("apt-get install ffmpeg"), "{e}");
    assert!(e.contains("NERFPP_FFMPEG"), "{e}");
    let e = run_err(
        &refs(&os(&[
            &"render",
            &"--model",
            &model,
            &"--path",
            &ns,
            &"--out",
            &root.join("y"),
            &"--video",
            &root.join("y.mp4"),
            &"--shard",
            &"0/2",
        ])),
        &[],
    );
    assert!(e.contains("nerfpp video"), "{e}");
}
