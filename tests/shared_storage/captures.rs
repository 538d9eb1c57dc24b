//! Output folders written whole, never merged; every read a bounded read of a regular file;
//! paths of a capture inside it; strict COLMAP text; a budget for images; degenerate cameras.

use super::*;

fn train_image(data: &Path) -> PathBuf {
    data.join("train/rgb/0001.png")
}

/// A Blender capture of one train view (`transforms_train.json`): `file_path` and
/// `camera_angle_x` as given.
fn blender(dir: &Path, file_path: &str, angle: f64) -> PathBuf {
    blender_file(dir, "transforms_train.json", file_path, angle)
}

/// [`blender`] in the file `name` (`transforms_train.json`: a train split of one view).
fn blender_file(dir: &Path, name: &str, file_path: &str, angle: f64) -> PathBuf {
    std::fs::create_dir_all(dir).expect("dir");
    let m = [
        [1.0, 0.0, 0.0, 0.0],
        [0.0, 1.0, 0.0, 0.0],
        [0.0, 0.0, 1.0, 0.5],
        [0.0, 0.0, 0.0, 1.0],
    ];
    let f = dir.join(name);
    std::fs::write(
        &f,
        serde_json::json!({"camera_angle_x": angle, "frames": [{"file_path": file_path, "transform_matrix": m}]})
            .to_string(),
    )
    .expect("transforms");
    f
}

fn import(src: &Path, out: &Path) -> std::process::Command {
    let mut c = nerfpp_cmd();
    c.arg("import").arg(src).arg("--out").arg(out);
    c
}

#[test]
fn synth_import_and_path_never_merge_into_older_output() {
    let root = tmp_dir("storage", "merge");
    let d = root.join("scene");
    let synth = |train: &str, extra: &[&str]| {
        let mut c = nerfpp_cmd();
        c.args([
            "synth", "--width", "8", "--height", "6", "--test", "1", "--path", "2",
        ])
        .args(["--train", train])
        .arg("--out")
        .arg(&d)
        .args(extra);
        c.output().expect("runs")
    };
    ok(&synth("4", &[]));
    let before = snapshot(&d);
    fails_with(&synth("2", &[]), &["not empty", "--overwrite"]);
    assert_eq!(snapshot(&d), before, "a refused synth changes nothing");
    ok(&synth("2", &["--overwrite"]));
    let views = std::fs::read_dir(d.join("train/rgb")).expect("rgb").count();
    assert_eq!(
        views, 2,
        "the old views are gone, not kept beside the new ones"
    );
    assert!(
        std::fs::read_dir(&root).expect("root").all(|e| !e
            .expect("entry")
            .file_name()
            .to_string_lossy()
            .starts_with('.')),
        "no staged folder left beside the output"
    );
    // A path written into the dataset it is made from: refused, scene.json untouched.
    let before = snapshot(&d);
    let o = nerfpp_cmd()
        .args(["path", "orbit", "--frames", "3", "--overwrite"])
        .arg("--data")
        .arg(&d)
        .arg("--out")
        .arg(&d)
        .output()
        .expect("runs");
    fails_with(&o, &["the dataset", "folder of its own"]);
    assert_eq!(snapshot(&d), before);
    // A path into a folder of older output: refused, then replaced whole.
    let p = root.join("path");
    let path = |frames: &str, extra: &[&str]| {
        nerfpp_cmd()
            .args(["path", "orbit", "--frames", frames])
            .arg("--data")
            .arg(&d)
            .arg("--out")
            .arg(&p)
            .args(extra)
            .output()
            .expect("runs")
    };
    ok(&path("5", &[]));
    fails_with(&path("3", &[]), &["not empty"]);
    ok(&path("3", &["--overwrite"]));
    assert_eq!(
        std::fs::read_dir(p.join("camera_path/pose"))
            .expect("poses")
            .count(),
        3
    );
    // An import into its own capture is refused, even with --overwrite, and so is one over
    // the folder of the capture's images.
    fails_with(
        &import(&d, &d).arg("--overwrite").output().expect("runs"),
        &["the capture"],
    );
    let before = snapshot(&d);
    fails_with(
        &import(&d, &d.join("train/rgb"))
            .arg("--overwrite")
            .output()
            .expect("runs"),
        &["which this command reads"],
    );
    assert_eq!(snapshot(&d), before);
    let _ = std::fs::remove_dir_all(&root);
}

#[cfg(unix)]
#[test]
fn devices_fifos_and_links_to_them_are_refused_without_a_hang() {
    let (root, data) = setup("devices");
    let pose = data.join("train/pose/0001.txt");
    let k = data.join("train/intrinsics/0001.txt");
    let view = |k: &Path, p: &Path| {
        let mut c = nerfpp_cmd();
        c.arg("render")
            .arg("--model")
            .arg(fixture("nerfnet_tiny.safetensors"))
            .arg("--intrinsics")
            .arg(k)
            .arg("--pose")
            .arg(p)
            .args(["--width", "4", "--height", "4", "--out"])
            .arg(root.join("v.png"));
        c
    };
    let limit = std::time::Duration::from_secs(60);
    fails_with(
        &output_within(&mut view(Path::new("/dev/zero"), &pose), limit),
        &["/dev/zero", "a device"],
    );
    let fifo = root.join("pose_fifo.txt");
    assert!(std::process::Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .expect("mkfifo")
        .success());
    fails_with(
        &output_within(&mut view(&k, &fifo), limit),
        &["pose_fifo.txt", "a FIFO"],
    );
    // A capture whose transforms.json is a link to a device.
    let cap = root.join("cap");
    std::fs::create_dir_all(&cap).expect("dir");
    std::os::unix::fs::symlink("/dev/zero", cap.join("transforms.json")).expect("link");
    fails_with(
        &output_within(&mut import(&cap, &root.join("imported")), limit),
        &["transforms.json", "a device"],
    );
    // A model that is a FIFO.
    let mut c = nerfpp_cmd();
    c.arg("render")
        .arg("--model")
        .arg(&fifo)
        .arg("--path")
        .arg(&data)
        .arg("--out")
        .arg(root.join("f"));
    fails_with(&output_within(&mut c, limit), &["a FIFO"]);
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn image_paths_that_leave_the_capture_are_refused_naming_the_entry() {
    let (root, data) = setup("escape");
    let outside = root.join("outside");
    std::fs::create_dir_all(&outside).expect("dir");
    std::fs::copy(train_image(&data), outside.join("img.png")).expect("image");
    let cap = root.join("cap");
    for fp in [
        "../outside/img",
        outside.join("img").to_str().expect("utf-8"),
    ] {
        blender(&cap, fp, 0.8);
        fails_with(
            &import(&cap, &root.join("out")).output().expect("runs"),
            &["frames[0].file_path", "not a path inside the capture"],
        );
    }
    assert!(!root.join("out").exists(), "nothing imported");
    // cam_dict: a key that climbs out.
    let cd = root.join("camdict");
    std::fs::create_dir_all(cd.join("image")).expect("dir");
    let k = [
        8.0, 0.0, 8.0, 0.0, 0.0, 8.0, 6.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0,
    ];
    let w2c = [
        1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.5, 0.0, 0.0, 0.0, 1.0,
    ];
    std::fs::write(
        cd.join("cam_dict_norm.json"),
        serde_json::json!({"../../outside/img.png": {"K": k, "W2C": w2c, "img_size": [16, 12]}})
            .to_string(),
    )
    .expect("camdict");
    fails_with(
        &import(&cd, &root.join("out")).output().expect("runs"),
        &["../../outside/img.png", "not a path inside the capture"],
    );
    // COLMAP: an image name that is absolute.
    let col = root.join("colmap");
    std::fs::create_dir_all(col.join("images")).expect("dir");
    std::fs::write(col.join("cameras.txt"), "1 PINHOLE 16 12 8 8 8 6\n").expect("cams");
    std::fs::write(
        col.join("images.txt"),
        format!(
            "1 1 0 0 0 0 0 0.5 1 {}\n\n",
            outside.join("img.png").display()
        ),
    )
    .expect("images");
    fails_with(
        &import(&col, &root.join("out")).output().expect("runs"),
        &["img.png", "not a path inside the capture"],
    );
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn colmap_text_without_its_points_lines_is_an_error() {
    let (root, data) = setup("colmap");
    let col = root.join("colmap");
    std::fs::create_dir_all(col.join("images")).expect("dir");
    let mut lines = String::new();
    for (i, name) in ["0001", "0002", "0003"].iter().enumerate() {
        std::fs::copy(
            data.join(format!("train/rgb/{name}.png")),
            col.join(format!("images/{name}.png")),
        )
        .expect("image");
        // No POINTS2D line after each image line.
        lines += &format!("{} 1 0 0 0 0 0 0.5 1 {name}.png\n", i + 1);
    }
    std::fs::write(col.join("cameras.txt"), "1 PINHOLE 16 12 8 8 8 6\n").expect("cams");
    std::fs::write(col.join("images.txt"), &lines).expect("images");
    fails_with(
        &import(&col, &root.join("out")).output().expect("runs"),
        &["images.txt", "POINTS2D"],
    );
    // With them (empty: no points), all three images.
    let with: String = lines.lines().map(|l| format!("{l}\n\n")).collect();
    std::fs::write(col.join("images.txt"), with).expect("images");
    let o = import(&col, &root.join("out")).output().expect("runs");
    ok(&o);
    assert!(
        String::from_utf8_lossy(&o.stdout).contains("imported 3 views"),
        "{}",
        String::from_utf8_lossy(&o.stdout)
    );
    let _ = std::fs::remove_dir_all(&root);
}

/// A PNG of `w`x`h` pixels, 8-bit grey, all black (well under a megabyte for 12000x12000).
fn big_png(path: &Path, w: u32, h: u32) {
    use image::ImageEncoder as _;
    let f = std::io::BufWriter::new(std::fs::File::create(path).expect("png"));
    let e = image::codecs::png::PngEncoder::new_with_quality(
        f,
        image::codecs::png::CompressionType::Fast,
        image::codecs::png::FilterType::NoFilter,
    );
    let px = vec![0u8; w as usize * h as usize];
    e.write_image(&px, w, h, image::ExtendedColorType::L8)
        .expect("encodes");
}

#[test]
fn images_are_decoded_within_a_budget_checked_before_decoding() {
    let (root, data) = setup("images");
    // One 12000x12000 image: under every per-view limit, over the image budget.
    let cap = root.join("big");
    blender(&cap, "big", 0.8);
    big_png(&cap.join("big.png"), 12000, 12000);
    let mut c = import(&cap, &root.join("out"));
    #[cfg(unix)]
    {
        // Refused from the header: well inside a 1 GiB address space.
        use std::os::unix::process::CommandExt as _;
        // SAFETY: setrlimit is async-signal-safe and touches only the child.
        unsafe {
            c.pre_exec(|| {
                let lim = libc::rlimit {
                    rlim_cur: 1 << 30,
                    rlim_max: 1 << 30,
                };
                libc::setrlimit(libc::RLIMIT_AS, &lim);
                Ok(())
            });
        }
    }
    fails_with(
        &c.output().expect("runs"),
        &["big.png", "12000x12000", "NERFPP_IMAGE_PIXELS"],
    );
    // A training set over the budget (here set low) is refused before any image is decoded.
    if gpu().is_some() {
        let run = root.join("run");
        fails_with(
            &train(&root, &data, &run, &["--iters", "1"])
                .env("NERFPP_IMAGE_PIXELS", "500")
                .output()
                .expect("runs"),
            &["over the image budget of 500 pixels", "NERFPP_IMAGE_PIXELS"],
        );
    }
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn degenerate_focal_lengths_are_refused_naming_the_file_and_view() {
    let (root, data) = setup("focal");
    std::fs::copy(train_image(&data), root.join("img.png")).expect("image");
    // Zero (an infinite focal length), near zero (one of 1e301 pixels), 180° (one of 1e-16).
    for (i, angle) in [0.0, 1e-300, std::f64::consts::PI].into_iter().enumerate() {
        let cap = root.join(format!("cap{i}"));
        blender(&cap, "img", angle);
        std::fs::copy(train_image(&data), cap.join("img.png")).expect("image");
        fails_with(
            &import(&cap, &root.join("out")).output().expect("runs"),
            &["transforms_train.json", "focal length"],
        );
    }
    // A camera path whose focal length is 1e-30.
    let path = root.join("path/camera_path");
    for sub in ["pose", "intrinsics"] {
        std::fs::create_dir_all(path.join(sub)).expect("dir");
    }
    std::fs::copy(
        data.join("camera_path/pose/0000.txt"),
        path.join("pose/0000.txt"),
    )
    .expect("pose");
    std::fs::write(
        path.join("intrinsics/0000.txt"),
        "1e-30 0 8 0\n0 1e-30 6 0\n0 0 1 0\n0 0 0 1\n",
    )
    .expect("intrinsics");
    let o = render_path_cmd(&path, &root.join("frames"))
        .args(["--width", "16", "--height", "12"])
        .output()
        .expect("runs");
    fails_with(&o, &["0000", "degenerate"]);
    let _ = std::fs::remove_dir_all(&root);
}
