//! Capture readers on fixtures made here from the built-in scene's cameras and images: every
//! format imports to the same cameras (projection of known 3-D points lands on the expected
//! pixels), a NeRF++ round trip keeps cameras to 1e-6, normalisation follows the official rule,
//! and malformed input gives an error naming the file, never a panic.

#[path = "../common/mod.rs"]
mod common;

mod import_cli;
use common::formats::{flat, write_npy};
use common::{nerfpp_cmd, succeeds};
use std::path::{Path, PathBuf};

use nerfpp::scene::dataset::{Dataset, View};
use nerfpp::scene::formats::{self, Format, ReadOptions};
use nerfpp::scene::geometry::project;
use nerfpp::scene::synth::{self, SynthOptions};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("nerfpp-scene-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("tmp dir");
    d
}

/// The built-in scene, small, rendered into `dir` (NeRF++ layout); returns its dataset.
fn scene(dir: &Path) -> Dataset {
    let opts = SynthOptions {
        width: 16,
        height: 12,
        n_train: 14,
        n_test: 2,
        n_path: 4,
        seed: 7,
    };
    synth::write(&opts, dir, &|_, _| {}).expect("synth")
}

fn ring(ds: &Dataset) -> Vec<View> {
    let mut v: Vec<View> = ds.splits["train"]
        .iter()
        .chain(&ds.splits["test"])
        .cloned()
        .collect();
    v.sort_by(|a, b| a.name.cmp(&b.name));
    v
}

/// Points of the scene's geometry: object, pedestal, pillars, a far ball.
const POINTS: [[f64; 3]; 5] = [
    [0.0, 0.0, 0.0],
    [0.0, 0.28, 0.0],
    [0.1, -0.1, 0.05],
    [2.9, 0.3, 0.6],
    [20.0, -4.0, 22.0],
];

fn assert_same_cameras(what: &str, got: &Dataset, want: &[View], tol: f64) {
    let views: Vec<&View> = got.views().map(|(_, v)| v).collect();
    assert_eq!(views.len(), want.len(), "{what}: view count");
    for w in want {
        let g = views
            .iter()
            .find(|v| v.name == w.name)
            .unwrap_or_else(|| panic!("{what}: view {} missing", w.name));
        assert_eq!(
            (g.width, g.height),
            (w.width, w.height),
            "{what} {}: size",
            w.name
        );
        for (a, b) in flat(&g.c2w).iter().zip(flat(&w.c2w)) {
            assert!(
                (a - b).abs() <= tol,
                "{what} {}: c2w {:?} vs {:?}",
                w.name,
                g.c2w,
                w.c2w
            );
        }
        for (a, b) in flat(&g.intrinsics).iter().zip(flat(&w.intrinsics)) {
            assert!(
                (a - b).abs() <= tol * 100.0,
                "{what} {}: K {:?} vs {:?}",
                w.name,
                g.intrinsics,
                w.intrinsics
            );
        }
        for p in POINTS {
            let (pg, zg) = project(&g.intrinsics, &g.c2w, p);
            let (pw, zw) = project(&w.intrinsics, &w.c2w, p);
            assert!(
                zg * zw > 0.0,
                "{what} {}: point {p:?} changes side of the camera",
                w.name
            );
            assert!(
                (pg[0] - pw[0]).abs() < 1e-4 && (pg[1] - pw[1]).abs() < 1e-4,
                "{what} {}: {p:?} projects to {pg:?}, expected {pw:?}",
                w.name
            );
        }
        assert!(g.image.is_some(), "{what} {}: image found", w.name);
    }
}

#[test]
fn projection_of_known_points_matches_in_every_format() {
    let root = tmp("formats");
    let ds = scene(&root.join("synth"));
    let want = ring(&ds);
    let opts = ReadOptions::default();

    // NeRF++ layout (what synth wrote).
    let got = formats::read(&root.join("synth"), Format::Auto, &opts).expect("nerfpp reads");
    let want_all: Vec<View> = ds
        .views()
        .map(|(_, v)| v.clone())
        .filter(|v| v.image.is_some())
        .collect();
    let got_img = Dataset {
        splits: got
            .splits
            .iter()
            .filter(|(s, _)| *s != "camera_path")
            .map(|(s, v)| (s.clone(), v.clone()))
            .collect(),
        ..Default::default()
    };
    assert_same_cameras("nerfpp", &got_img, &want_all, 1e-9);
    assert_eq!(
        got.splits["camera_path"].len(),
        4,
        "image-less camera_path split"
    );

    for fx in common::formats::write_formats(&root, &want) {
        let got = formats::read(&fx.dir, Format::Auto, &opts)
            .unwrap_or_else(|e| panic!("{} reads: {e}", fx.name));
        if fx.name == "instant-ngp" {
            assert!(
                got.warnings.iter().any(|w| w.contains("missing.png")),
                "missing frame warned: {:?}",
                got.warnings
            );
        }
        assert_same_cameras(fx.name, &got, &want, 1e-9);
    }
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn round_trip_and_normalisation() {
    let root = tmp("roundtrip");
    let ds = scene(&root.join("synth"));
    let mut read =
        formats::read(&root.join("synth"), Format::Auto, &ReadOptions::default()).expect("reads");
    // Move the scene away and scale it, then normalise: the official rule brings it back.
    for views in read.splits.values_mut() {
        for v in views {
            for r in 0..3 {
                v.c2w[r][3] = 7.0 * v.c2w[r][3] + [3.0, -2.0, 10.0][r];
            }
        }
    }
    read.normalize(1.0);
    let centres: Vec<[f64; 3]> = read
        .views()
        .map(|(_, v)| [v.c2w[0][3], v.c2w[1][3], v.c2w[2][3]])
        .collect();
    let mean = [0, 1, 2].map(|i| centres.iter().map(|c| c[i]).sum::<f64>() / centres.len() as f64);
    assert!(
        mean.iter().all(|m| m.abs() < 1e-9),
        "mean camera centre at the origin: {mean:?}"
    );
    let rmax = centres
        .iter()
        .map(|c| (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt())
        .fold(0.0, f64::max);
    assert!(
        (rmax - 1.0 / 1.1).abs() < 1e-9,
        "farthest camera at 1/1.1: {rmax}"
    );
    read.check_inside_sphere()
        .expect("inside after normalisation");
    // The transform maps the moved capture's centres onto the normalised ones.
    let t = read.transform;
    let orig = ds.splits["train"][0].c2w;
    let moved = [0, 1, 2].map(|r| 7.0 * orig[r][3] + [3.0, -2.0, 10.0][r]);
    let n = read.splits["train"]
        .iter()
        .find(|v| v.name == ds.splits["train"][0].name)
        .expect("view")
        .c2w;
    let mapped = t.apply(moved);
    assert!(
        (0..3).all(|i| (mapped[i] - n[i][3]).abs() < 1e-9),
        "transform {t:?}"
    );
    // Write → read: identical cameras to 1e-6.
    let out = root.join("out");
    formats::nerfpp::write(&read, &out, [1.0; 3], &|_, _| {}).expect("writes");
    let back = formats::read(&out, Format::Nerfpp, &ReadOptions::default()).expect("reads back");
    for (split, views) in &read.splits {
        for v in views {
            let b = back.splits[split]
                .iter()
                .find(|x| x.name == v.name)
                .expect("view back");
            for (x, y) in flat(&v.c2w).iter().zip(flat(&b.c2w)) {
                assert!((x - y).abs() < 1e-6, "{split}/{}: c2w round trip", v.name);
            }
        }
    }
    assert!(
        (back.transform.scale - read.transform.scale).abs() < 1e-12,
        "scene.json keeps the transform"
    );
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn built_in_scene_is_deterministic_and_has_ground_truth() {
    let a = tmp("det_a");
    let b = tmp("det_b");
    scene(&a);
    scene(&b);
    for f in [
        "train/rgb/0001.png",
        "train/depth/0001.pfm",
        "train/mask/0001.png",
        "test/pose/0000.txt",
        "camera_path/pose/0003.txt",
    ] {
        let (x, y) = (
            std::fs::read(a.join(f)).unwrap_or_else(|_| panic!("{f} written")),
            std::fs::read(b.join(f)).expect("written"),
        );
        assert_eq!(x, y, "{f} identical for the same seed and resolution");
    }
    // The background really spans the inverted sphere: some pixel sees the sky (depth ~1000),
    // some the pillars at distance ~3, some the object inside the unit sphere.
    let ds = synth::cameras(&SynthOptions {
        width: 32,
        height: 24,
        ..Default::default()
    });
    let (mut near, mut mid, mut sky) = (0, 0, 0);
    for v in ds.splits["train"].iter().take(8) {
        let (_, depth, mask) = synth::render_view(v);
        for (d, m) in depth.iter().zip(&mask) {
            if *m {
                near += 1
            } else if *d < 10.0 {
                mid += 1
            } else if *d > 500.0 {
                sky += 1
            }
        }
    }
    assert!(
        near > 0 && mid > 0 && sky > 0,
        "fg {near}, pillars {mid}, sky {sky}"
    );
    let _ = std::fs::remove_dir_all(&a);
    let _ = std::fs::remove_dir_all(&b);
}

fn expect_err(src: &Path, format: Format, needles: &[&str]) {
    let r = std::panic::catch_unwind(|| formats::read(src, format, &ReadOptions::default()));
    let e = r.expect("no panic").expect_err("rejected");
    let text = e.to_string();
    for n in needles {
        assert!(text.contains(n), "error `{text}` lacks `{n}`");
    }
}

#[test]
fn bad_input_is_a_clear_error() {
    let root = tmp("bad");
    let good = root.join("good");
    scene(&good);
    let fresh = |name: &str| -> PathBuf {
        let d = root.join(name);
        copy_dir(&good, &d);
        d
    };
    // Wrong matrix size, non-numeric, NaN, not a rotation.
    let d = fresh("size");
    std::fs::write(d.join("train/pose/0001.txt"), "1 0 0 0\n0 1 0 0\n0 0 1 0\n").expect("w");
    expect_err(&d, Format::Nerfpp, &["0001.txt", "16 numbers"]);
    let d = fresh("nonnum");
    std::fs::write(
        d.join("train/intrinsics/0001.txt"),
        "8 0 8 0\n0 eight 6 0\n0 0 1 0\n0 0 0 1\n",
    )
    .expect("w");
    expect_err(&d, Format::Nerfpp, &["intrinsics/0001.txt:2", "`eight`"]);
    let d = fresh("nan");
    std::fs::write(
        d.join("train/pose/0001.txt"),
        "1 0 0 NaN\n0 1 0 0\n0 0 1 0\n0 0 0 1\n",
    )
    .expect("w");
    expect_err(&d, Format::Nerfpp, &["0001.txt", "not finite"]);
    let d = fresh("rot");
    std::fs::write(
        d.join("train/pose/0001.txt"),
        "1 0 0 0\n0 2 0 0\n0 0 1 0\n0 0 0 1\n",
    )
    .expect("w");
    expect_err(&d, Format::Nerfpp, &["0001.txt", "not a rotation"]);
    // Count mismatch, missing image, mixed resolution, empty split.
    let d = fresh("count");
    std::fs::remove_file(d.join("train/intrinsics/0001.txt")).expect("rm");
    expect_err(&d, Format::Nerfpp, &["pose files", "intrinsics files"]);
    let d = fresh("missing");
    std::fs::rename(d.join("train/rgb/0001.png"), d.join("train/rgb/zzzz.png")).expect("mv");
    expect_err(&d, Format::Nerfpp, &["no image named `0001`"]);
    let d = fresh("mixed");
    nerfpp::image_io::write_png(&d.join("train/rgb/0001.png"), 8, 6, &vec![[0.5; 3]; 48])
        .expect("png");
    expect_err(&d, Format::Nerfpp, &["mixes resolutions", "0001"]);
    let d = fresh("empty");
    for sub in ["pose", "intrinsics", "rgb", "mask", "depth"] {
        let _ = std::fs::remove_dir_all(d.join("test").join(sub));
        std::fs::create_dir_all(d.join("test").join(sub)).expect("dir");
    }
    expect_err(&d, Format::Nerfpp, &["split `test` is empty"]);
    let d = fresh("unreadable");
    std::fs::write(d.join("train/rgb/0001.png"), b"not a png").expect("w");
    expect_err(&d, Format::Nerfpp, &["0001.png", "unreadable image"]);
    // Other formats: malformed JSON, wrong npy shape, unsupported COLMAP model, unknown layout.
    let d = root.join("badjson");
    std::fs::create_dir_all(&d).expect("dir");
    std::fs::write(
        d.join("transforms.json"),
        "{\"frames\": [{\"file_path\": \"x\"}]",
    )
    .expect("w");
    expect_err(&d, Format::Blender, &["transforms.json", "not JSON"]);
    std::fs::write(d.join("transforms.json"), "{\"frames\": 3}").expect("w");
    expect_err(&d, Format::Blender, &["transforms.json", "frames"]);
    let d = root.join("badnpy");
    std::fs::create_dir_all(d.join("images")).expect("dir");
    write_npy(&d.join("poses_bounds.npy"), 1, &[0.0; 17]);
    let mut b = std::fs::read(d.join("poses_bounds.npy")).expect("r");
    let pos = b
        .windows(9)
        .position(|w| w == b"(1, 17), ")
        .expect("shape in header");
    b[pos..pos + 9].copy_from_slice(b"(17, 1), ");
    std::fs::write(d.join("poses_bounds.npy"), b).expect("w");
    expect_err(&d, Format::Llff, &["poses_bounds.npy", "N x 17"]);
    let d = root.join("badcolmap");
    std::fs::create_dir_all(&d).expect("dir");
    std::fs::write(
        d.join("cameras.txt"),
        "1 OPENCV_FISHEYE 16 12 8 8 8 6 0 0 0 0\n",
    )
    .expect("w");
    std::fs::write(d.join("images.txt"), "").expect("w");
    expect_err(
        &d,
        Format::Colmap,
        &["cameras.txt", "OPENCV_FISHEYE", "not supported"],
    );
    std::fs::write(d.join("cameras.txt"), "1 PINHOLE 16 12 8 8\n").expect("w");
    expect_err(&d, Format::Colmap, &["cameras.txt", "takes 4 parameters"]);
    expect_err(
        &root.join("nothing-here"),
        Format::Auto,
        &["cannot tell the capture format"],
    );
    // Cameras outside the unit sphere, named.
    let mut ds = formats::read(&good, Format::Auto, &ReadOptions::default()).expect("reads");
    ds.splits.get_mut("train").expect("train")[0].c2w[0][3] = 3.0;
    let e = ds.check_inside_sphere().expect_err("outside");
    assert!(
        e.to_string().contains("`0001`") && e.to_string().contains("normalize the scene"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn camera_paths_orbit_spiral_and_interpolate() {
    use nerfpp::scene::path;
    let ds = synth::cameras(&SynthOptions::default());
    let train = &ds.splits["train"];
    let focus = path::focus_point(train);
    assert!(
        focus
            .iter()
            .zip([0.0, 0.05, 0.0])
            .all(|(a, b)| (a - b).abs() < 1e-6),
        "all optical axes meet at the look-at point: {focus:?}"
    );
    for spiral in [false, true] {
        let p = path::orbit(train, 36, spiral, 1.0);
        assert_eq!(p.len(), 36);
        for v in &p {
            nerfpp::scene::matrix_txt::check_pose(&v.c2w, Path::new("orbit")).expect("a rotation");
            let c = [v.c2w[0][3], v.c2w[1][3], v.c2w[2][3]];
            let r = (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt();
            assert!(r < 1.0 && r > 0.5, "orbit radius {r}");
            let (px, z) = project(&v.intrinsics, &v.c2w, focus);
            assert!(
                z > 0.0
                    && (px[0] - v.width as f64 / 2.0).abs() < 1e-6
                    && (px[1] - v.height as f64 / 2.0).abs() < 1e-6,
                "looks at the focus point: {px:?}"
            );
        }
        if !spiral {
            let dist: Vec<f64> = p
                .iter()
                .map(|v| {
                    (0..3)
                        .map(|k| (v.c2w[k][3] - focus[k]).powi(2))
                        .sum::<f64>()
                        .sqrt()
                })
                .collect();
            assert!(
                dist.iter().all(|r| (r - dist[0]).abs() < 1e-9),
                "orbit keeps its distance to the focus point: {dist:?}"
            );
        }
    }
    // Interpolation passes through the keys, rotations stay rotations, positions are C¹.
    let keys: Vec<&View> = train.iter().step_by(8).collect();
    let p = path::interpolate(&keys, 3 * (keys.len() - 1) + 1);
    for (i, k) in keys.iter().enumerate() {
        let v = &p[3 * i];
        assert!(
            flat(&v.c2w)
                .iter()
                .zip(flat(&k.c2w))
                .all(|(a, b)| (a - b).abs() < 1e-9),
            "frame {} is key {i}",
            3 * i
        );
    }
    let dense = path::interpolate(&keys, 400);
    let pos = |v: &View| [v.c2w[0][3], v.c2w[1][3], v.c2w[2][3]];
    let mut worst = 0.0f64;
    for w in dense.windows(3) {
        let (a, b, c) = (pos(&w[0]), pos(&w[1]), pos(&w[2]));
        nerfpp::scene::matrix_txt::check_pose(&w[1].c2w, Path::new("interp")).expect("a rotation");
        worst = worst.max(
            (0..3)
                .map(|k| ((c[k] - b[k]) - (b[k] - a[k])).abs())
                .fold(0.0, f64::max),
        );
    }
    assert!(
        worst < 1e-3,
        "velocity continuous (second difference {worst:.2e})"
    );
}

fn copy_dir(src: &Path, dst: &Path) {
    std::fs::create_dir_all(dst).expect("dir");
    for e in std::fs::read_dir(src).expect("read dir").flatten() {
        let p = e.path();
        let t = dst.join(e.file_name());
        if p.is_dir() {
            copy_dir(&p, &t)
        } else {
            std::fs::copy(&p, &t).expect("copy");
        }
    }
}
