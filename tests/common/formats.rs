//! Fixtures of every capture format, written from the built-in scene's cameras and images: what
//! the format tests read back, and what the fuzz test mutates.

use std::path::{Path, PathBuf};

use nerfpp::scene::dataset::View;
use nerfpp::scene::geometry::{rigid_inverse, rot_to_quat, Mat4};

/// One written fixture: its format's name, its folder, and the files that hold its cameras.
pub struct FormatFixture {
    pub name: &'static str,
    pub dir: PathBuf,
    pub camera_files: Vec<PathBuf>,
}

pub fn flat(m: &Mat4) -> Vec<f64> {
    m.iter().flatten().copied().collect()
}

pub fn json_mat(m: &Mat4) -> serde_json::Value {
    serde_json::json!(m.iter().map(|r| r.to_vec()).collect::<Vec<_>>())
}

pub fn copy_images(views: &[View], dir: &Path, suffix: &str) {
    std::fs::create_dir_all(dir).expect("dir");
    for v in views {
        std::fs::copy(
            v.image.as_ref().expect("image"),
            dir.join(format!("{}{suffix}", v.name)),
        )
        .expect("copy");
    }
}

pub fn write_npy(path: &Path, n: usize, data: &[f64]) {
    let mut header = format!("{{'descr': '<f8', 'fortran_order': False, 'shape': ({n}, 17), }}");
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
    bytes.extend((header.len() as u16).to_le_bytes());
    bytes.extend(header.as_bytes());
    data.iter().for_each(|x| bytes.extend(x.to_le_bytes()));
    std::fs::write(path, bytes).expect("write npy");
}

/// Writes `want` as a COLMAP model (text or binary) with its images.
fn write_colmap(root: &Path, want: &[View], binary: bool) -> FormatFixture {
    let d = root.join(if binary { "colmap_bin" } else { "colmap_txt" });
    copy_images(want, &d.join("images"), ".png");
    let sparse = d.join("sparse/0");
    std::fs::create_dir_all(&sparse).expect("dir");
    let k = &want[0].intrinsics;
    let poses: Vec<([f64; 4], [f64; 3], String)> = want
        .iter()
        .map(|v| {
            let w2c = rigid_inverse(&v.c2w);
            (
                rot_to_quat(&w2c),
                [w2c[0][3], w2c[1][3], w2c[2][3]],
                format!("{}.png", v.name),
            )
        })
        .collect();
    let files = if binary {
        let mut cb = 1u64.to_le_bytes().to_vec();
        cb.extend(1i32.to_le_bytes());
        cb.extend(1i32.to_le_bytes()); // PINHOLE
        cb.extend((want[0].width as u64).to_le_bytes());
        cb.extend((want[0].height as u64).to_le_bytes());
        for p in [k[0][0], k[1][1], k[0][2], k[1][2]] {
            cb.extend(p.to_le_bytes());
        }
        std::fs::write(sparse.join("cameras.bin"), cb).expect("write");
        let mut ib = (poses.len() as u64).to_le_bytes().to_vec();
        for (i, (q, t, name)) in poses.iter().enumerate() {
            ib.extend((i as i32 + 1).to_le_bytes());
            q.iter().chain(t).for_each(|x| ib.extend(x.to_le_bytes()));
            ib.extend(1i32.to_le_bytes());
            ib.extend(name.as_bytes());
            ib.push(0);
            ib.extend(1u64.to_le_bytes());
            ib.extend(1.5f64.to_le_bytes());
            ib.extend(2.5f64.to_le_bytes());
            ib.extend((-1i64).to_le_bytes());
        }
        std::fs::write(sparse.join("images.bin"), ib).expect("write");
        vec![sparse.join("cameras.bin"), sparse.join("images.bin")]
    } else {
        std::fs::write(
            sparse.join("cameras.txt"),
            format!(
                "# camera list\n1 PINHOLE {} {} {} {} {} {}\n",
                want[0].width, want[0].height, k[0][0], k[1][1], k[0][2], k[1][2]
            ),
        )
        .expect("write");
        let mut t = String::from("# image list\n");
        for (i, (q, tv, name)) in poses.iter().enumerate() {
            t += &format!(
                "{} {} {} {} {} {} {} {} 1 {name}\n1.5 2.5 -1\n",
                i + 1,
                q[0],
                q[1],
                q[2],
                q[3],
                tv[0],
                tv[1],
                tv[2]
            );
        }
        std::fs::write(sparse.join("images.txt"), t).expect("write");
        vec![sparse.join("cameras.txt"), sparse.join("images.txt")]
    };
    FormatFixture {
        name: if binary { "colmap bin" } else { "colmap txt" },
        dir: d,
        camera_files: files,
    }
}

/// Writes `want` (views with images) under `root` as cam_dict, Blender, instant-ngp (with one
/// frame whose image is missing), LLFF and COLMAP text and binary.
pub fn write_formats(root: &Path, want: &[View]) -> Vec<FormatFixture> {
    let mut out = Vec::new();
    // cam_dict_norm.json
    let d = root.join("camdict");
    copy_images(want, &d.join("image"), ".png");
    let mut cd = serde_json::Map::new();
    for v in want {
        cd.insert(format!("{}.png", v.name), serde_json::json!({"K": flat(&v.intrinsics), "W2C": flat(&rigid_inverse(&v.c2w)), "img_size": [v.width, v.height]}));
    }
    let f = d.join("cam_dict_norm.json");
    std::fs::write(&f, serde_json::Value::Object(cd).to_string()).expect("write");
    out.push(FormatFixture {
        name: "camdict",
        dir: d,
        camera_files: vec![f],
    });

    // Blender (camera_angle_x, extensionless file_path) and instant-ngp (fl_x...) transforms.
    let d = root.join("blender");
    copy_images(want, &d.join("train"), ".png");
    let gl = |m: &Mat4| {
        let mut g = *m;
        for r in g.iter_mut().take(3) {
            r[1] = -r[1];
            r[2] = -r[2];
        }
        g
    };
    let (w, fx) = (want[0].width as f64, want[0].intrinsics[0][0]);
    let frames: Vec<_> = want.iter().map(|v| serde_json::json!({"file_path": format!("./train/{}", v.name), "transform_matrix": json_mat(&gl(&v.c2w))})).collect();
    let f = d.join("transforms_train.json");
    std::fs::write(
        &f,
        serde_json::json!({"camera_angle_x": 2.0 * (0.5 * w / fx).atan(), "frames": frames})
            .to_string(),
    )
    .expect("write");
    out.push(FormatFixture {
        name: "blender",
        dir: d,
        camera_files: vec![f],
    });
    let d = root.join("ngp");
    copy_images(want, &d.join("images"), ".png");
    let mut frames: Vec<_> = want.iter().map(|v| serde_json::json!({"file_path": format!("images/{}.png", v.name), "transform_matrix": json_mat(&gl(&v.c2w))})).collect();
    frames.push(serde_json::json!({"file_path": "images/missing.png", "transform_matrix": json_mat(&gl(&want[0].c2w))}));
    let k = &want[0].intrinsics;
    let f = d.join("transforms.json");
    std::fs::write(&f, serde_json::json!({"fl_x": k[0][0], "fl_y": k[1][1], "cx": k[0][2], "cy": k[1][2], "w": want[0].width, "h": want[0].height, "frames": frames}).to_string()).expect("write");
    out.push(FormatFixture {
        name: "instant-ngp",
        dir: d,
        camera_files: vec![f],
    });

    // LLFF poses_bounds.npy (f64, N x 17; LLFF columns [down, right, back]).
    let d = root.join("llff");
    copy_images(want, &d.join("images"), ".png");
    let mut rows = Vec::new();
    for v in want {
        let c = &v.c2w;
        let (h, w, f) = (v.height as f64, v.width as f64, v.intrinsics[0][0]);
        for r in 0..3 {
            rows.extend_from_slice(&[c[r][1], c[r][0], -c[r][2], c[r][3], [h, w, f][r]]);
        }
        rows.extend_from_slice(&[0.1, 5.0]);
    }
    let f = d.join("poses_bounds.npy");
    write_npy(&f, want.len(), &rows);
    out.push(FormatFixture {
        name: "llff",
        dir: d,
        camera_files: vec![f],
    });

    // COLMAP text and binary.
    out.push(write_colmap(root, want, false));
    out.push(write_colmap(root, want, true));
    out
}
