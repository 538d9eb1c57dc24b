//! Mutation fuzzing of every reader that takes a user's file: datasets of each capture format,
//! camera-path JSON, model files (safetensors), ray JSON and images. Each fixture is mutated
//! (bit flips, byte overwrites with interesting values, truncation, duplication and deletion of
//! ranges, insertion of digits and JSON punctuation) by a seeded generator, and parsed. No input
//! may panic, take longer than a second, or ask for a single allocation over 256 MiB (this test
//! binary's allocator refuses it, which aborts the test).
//!
//! Time budget: NERFPP_FUZZ_SECONDS (default 40) split over the readers; seed NERFPP_FUZZ_SEED.
//! A failing input is written to NERFPP_FUZZ_OUT (default the temp folder) for replay.

mod common;
use common::*;

use std::alloc::{GlobalAlloc, Layout, System};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use nerfpp::model::SplitMix64;
use nerfpp::scene::formats::{self, Format, ReadOptions};

/// Refuses any single allocation over `MAX_ALLOC` (null: the process aborts with a message).
struct Bounded;
const MAX_ALLOC: usize = 256 << 20;

// SAFETY: forwards to the system allocator; only refuses oversized requests by returning null,
// which GlobalAlloc allows.
unsafe impl GlobalAlloc for Bounded {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if layout.size() > MAX_ALLOC {
            return std::ptr::null_mut();
        }
        // SAFETY: same layout contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: ptr came from System.alloc with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if new_size > MAX_ALLOC {
            return std::ptr::null_mut();
        }
        // SAFETY: as above.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static ALLOC: Bounded = Bounded;

const INTERESTING: [&[u8]; 14] = [
    b"0",
    b"-1",
    b"1e308",
    b"NaN",
    b"4294967296",
    b"18446744073709551615",
    b"{",
    b"}",
    b"[",
    b"]",
    b",",
    b"\"",
    b"\xff\xff\xff\x7f",
    b"\x00\x00\x00\x80",
];

fn mutate(rng: &mut SplitMix64, input: &[u8]) -> Vec<u8> {
    let mut b = input.to_vec();
    let n_mut = 1 + (rng.next_u64() % 4) as usize;
    for _ in 0..n_mut {
        let len = b.len().max(1);
        let pos = (rng.next_u64() as usize) % len;
        match rng.next_u64() % 7 {
            0 if !b.is_empty() => b[pos] ^= 1 << (rng.next_u64() % 8),
            1 if !b.is_empty() => b[pos] = rng.next_u64() as u8,
            2 => b.truncate(pos),
            3 => {
                let piece = INTERESTING[(rng.next_u64() as usize) % INTERESTING.len()];
                let at = pos.min(b.len());
                b.splice(at..at, piece.iter().copied());
            }
            4 if !b.is_empty() => {
                let end = (pos + 1 + (rng.next_u64() as usize) % 64).min(b.len());
                b.drain(pos.min(end)..end);
            }
            5 if !b.is_empty() => {
                let end = (pos + 1 + (rng.next_u64() as usize) % 256).min(b.len());
                let chunk: Vec<u8> = b[pos.min(end)..end].to_vec();
                b.splice(end..end, chunk);
            }
            _ if b.len() >= 4 => {
                // Overwrite a 4- or 8-byte word with a large or negative count.
                let w: [u8; 8] = match rng.next_u64() % 3 {
                    0 => u64::MAX.to_le_bytes(),
                    1 => (1u64 << 40).to_le_bytes(),
                    _ => (-1i64).to_le_bytes(),
                };
                let k = if b.len() >= 8 && rng.next_u64() % 2 == 0 {
                    8
                } else {
                    4
                };
                let at = pos.min(b.len() - k);
                b[at..at + k].copy_from_slice(&w[..k]);
            }
            _ => {}
        }
    }
    b
}

struct Target {
    name: String,
    /// The file that gets the mutated bytes.
    file: PathBuf,
    original: Vec<u8>,
    parse: Box<dyn Fn(&Path) -> bool + Send + Sync>,
}

fn fuzz(targets: Vec<Target>, budget: Duration, seed: u64) {
    let out_dir = std::env::var_os("NERFPP_FUZZ_OUT")
        .map(PathBuf::from)
        .unwrap_or_else(std::env::temp_dir);
    let per = budget / targets.len() as u32;
    let mut report = Vec::new();
    for (ti, t) in targets.into_iter().enumerate() {
        let t = std::sync::Arc::new(t);
        let mut rng = SplitMix64(seed ^ (ti as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
        let start = Instant::now();
        let (mut cases, mut accepted) = (0u64, 0u64);
        while start.elapsed() < per {
            let input = mutate(&mut rng, &t.original);
            std::fs::write(&t.file, &input).expect("write case");
            let (tx, rx) = std::sync::mpsc::channel();
            let tc = t.clone();
            std::thread::spawn(move || {
                let r =
                    std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| (tc.parse)(&tc.file)));
                let _ = tx.send(r);
            });
            let keep = |why: &str| {
                let f = out_dir.join(format!(
                    "nerfpp-fuzz-{}-{cases}.bin",
                    t.name.replace(' ', "_")
                ));
                std::fs::write(&f, &input).expect("save case");
                panic!(
                    "{}: {why} on case {cases} (saved to {})",
                    t.name,
                    f.display()
                );
            };
            match rx.recv_timeout(Duration::from_secs(1)) {
                Ok(Ok(ok)) => accepted += u64::from(ok),
                Ok(Err(_)) => keep("a panic"),
                Err(_) => keep("no answer within 1 s (a hang)"),
            }
            cases += 1;
        }
        std::fs::write(&t.file, &t.original).expect("restore");
        assert!(
            (t.parse)(&t.file),
            "{}: the unmutated fixture reads",
            t.name
        );
        report.push(format!("{}: {cases} cases ({accepted} accepted)", t.name));
    }
    eprintln!("fuzzed for {budget:?}:\n  {}", report.join("\n  "));
}

fn dataset_target(name: &str, dir: &Path, file: &Path) -> Target {
    let d = dir.to_path_buf();
    Target {
        name: name.into(),
        file: file.to_path_buf(),
        original: std::fs::read(file).expect("fixture"),
        parse: Box::new(move |_| formats::read(&d, Format::Auto, &ReadOptions::default()).is_ok()),
    }
}

#[test]
fn no_user_file_panics_hangs_or_allocates_without_bound() {
    let budget = Duration::from_secs_f64(
        std::env::var("NERFPP_FUZZ_SECONDS")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(40.0),
    );
    let seed = std::env::var("NERFPP_FUZZ_SEED")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(0xF022);
    let root = tmp_dir("fuzz", "readers");
    let ds = synth_scene(&root.join("synth"), (16, 12), (3, 1, 2), 9);
    let mut want: Vec<_> = ds.splits["train"].to_vec();
    want.sort_by(|a, b| a.name.cmp(&b.name));
    let mut targets = Vec::new();
    // The NeRF++ layout: a pose and an intrinsics file.
    let first = &want[0].name;
    for sub in ["pose", "intrinsics"] {
        let f = root.join(format!("synth/train/{sub}/{first}.txt"));
        targets.push(dataset_target(
            &format!("nerfpp {sub}"),
            &root.join("synth"),
            &f,
        ));
    }
    for fx in common::formats::write_formats(&root, &want) {
        for f in &fx.camera_files {
            let name = format!("{} {}", fx.name, f.file_name().unwrap().to_string_lossy());
            targets.push(dataset_target(&name, &fx.dir, f));
        }
    }
    // Camera-path JSON.
    let path_json = root.join("path.json");
    let frames: Vec<_> = want
        .iter()
        .map(|v| serde_json::json!({"c2w": v.c2w.iter().flatten().collect::<Vec<_>>(), "intrinsics": v.intrinsics.iter().flatten().collect::<Vec<_>>()}))
        .collect();
    std::fs::write(
        &path_json,
        serde_json::json!({"width": 16, "height": 12, "frames": frames}).to_string(),
    )
    .expect("path");
    targets.push(Target {
        name: "camera path json".into(),
        file: path_json.clone(),
        original: std::fs::read(&path_json).expect("path"),
        parse: Box::new(|p| nerfpp::scene::path::read_json(p).is_ok()),
    });
    // Model files: nerfpp's, official checkpoints, their args.txt.
    targets.extend(model_targets(&root));
    targets.extend(nerfstudio_targets(&root, &ds.splits["camera_path"]));
    // Ray JSON.
    let rays = root.join("rays.json");
    std::fs::write(
        &rays,
        r#"{"ray_o": [[0.1, 0.0, 0.0], [0.0, 0.2, 0.1]], "ray_d": [[0.0, 0.0, 1.0], [0.3, 0.1, 0.9]], "min_depth": 0.0001}"#,
    )
    .expect("rays");
    targets.push(Target {
        name: "ray json".into(),
        file: rays.clone(),
        original: std::fs::read(&rays).expect("rays"),
        parse: Box::new(|p| nerfpp::rays_json::load(p).is_ok()),
    });
    // An image.
    let img = root.join("image.png");
    std::fs::copy(want[0].image.as_ref().expect("image"), &img).expect("image");
    targets.push(Target {
        name: "png image".into(),
        file: img.clone(),
        original: std::fs::read(&img).expect("image"),
        parse: Box::new(|p| nerfpp::scene::formats::nerfpp::load_rgb(p, [1.0; 3]).is_ok()),
    });
    fuzz(targets, budget, seed);
    let _ = std::fs::remove_dir_all(&root);
}

/// A model file, official checkpoints (both containers; the args.txt beside them), and an
/// args.txt.
fn model_targets(root: &Path) -> Vec<Target> {
    let mut targets = Vec::new();
    let model = root.join("model.safetensors");
    std::fs::copy(fixture("nerfnet_tiny.safetensors"), &model).expect("model");
    targets.push(Target {
        name: "model safetensors".into(),
        file: model.clone(),
        original: std::fs::read(&model).expect("model"),
        parse: Box::new(|p| nerfpp::model::Model::load(p).is_ok()),
    });
    for name in ["model_000096.pth", "model_000096_legacy.pth"] {
        let f = root.join(name);
        std::fs::copy(fixture(&format!("official/{name}")), &f).expect("pth");
        targets.push(Target {
            name: format!("official {name}"),
            file: f.clone(),
            original: std::fs::read(&f).expect("pth"),
            parse: Box::new(|p| nerfpp::model::pth::read(p, None).is_ok()),
        });
    }
    let args = root.join("args.txt");
    std::fs::copy(fixture("official/args.txt"), &args).expect("args");
    let pth = root.join("model_000096.pth");
    targets.push(Target {
        name: "official args.txt".into(),
        file: args.clone(),
        original: std::fs::read(&args).expect("args"),
        parse: Box::new(move |_| nerfpp::model::pth::read(&pth, None).is_ok()),
    });
    targets
}

/// A nerfstudio camera path (of `path`) and dataparser transform.
fn nerfstudio_targets(root: &Path, path: &[nerfpp::scene::dataset::View]) -> Vec<Target> {
    let mut targets = Vec::new();
    let ns = root.join("ns_path.json");
    std::fs::write(
        &ns,
        nerfpp::scene::nerfstudio::camera_path_json(path, 24.0, None).to_string(),
    )
    .expect("ns");
    targets.push(Target {
        name: "nerfstudio camera path".into(),
        file: ns.clone(),
        original: std::fs::read(&ns).expect("ns"),
        parse: Box::new(|p| {
            std::fs::read_to_string(p)
                .ok()
                .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
                .filter(nerfpp::scene::nerfstudio::is_camera_path)
                .map(|v| nerfpp::scene::nerfstudio::parse_camera_path(&v, p, None, None).is_ok())
                .unwrap_or(false)
        }),
    });
    let dp = root.join("dataparser_transforms.json");
    std::fs::write(&dp, r#"{"transform": [[1.0, 0.0, 0.0, 0.1], [0.0, 0.0, -1.0, 0.2], [0.0, 1.0, 0.0, -0.3]], "scale": 0.25}"#)
        .expect("dp");
    targets.push(Target {
        name: "nerfstudio dataparser transform".into(),
        file: dp.clone(),
        original: std::fs::read(&dp).expect("dp"),
        parse: Box::new(|p| nerfpp::scene::nerfstudio::DataparserTransform::read(p).is_ok()),
    });
    targets
}
