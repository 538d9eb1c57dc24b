//! PSNR per frame between two render folders (the colour frames `NAME.png` both hold), with
//! the estimate a checked render (`render --fast`) recorded for the frame in the second
//! folder's render.json beside it:
//!
//! `cargo run --example frame_psnr -- EXACT_DIR FAST_DIR`

use std::path::Path;

fn load(p: &Path) -> Vec<[f64; 3]> {
    let img = image::open(p)
        .unwrap_or_else(|e| panic!("{}: {e}", p.display()))
        .to_rgb8();
    img.pixels()
        .map(|q| {
            [
                q[0] as f64 / 255.0,
                q[1] as f64 / 255.0,
                q[2] as f64 / 255.0,
            ]
        })
        .collect()
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let (a, b) = match args.as_slice() {
        [_, a, b] => (Path::new(a), Path::new(b)),
        _ => {
            eprintln!("usage: frame_psnr EXACT_DIR FAST_DIR");
            std::process::exit(2);
        }
    };
    let summary: serde_json::Value = std::fs::read_to_string(b.join("render.json"))
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or_default();
    let frames = summary["frames"].as_array().cloned().unwrap_or_default();
    let mut names: Vec<String> = std::fs::read_dir(a)
        .expect("exact folder")
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".png") && !n.contains('_'))
        .collect();
    names.sort();
    println!(
        "{:<10} {:>10} {:>10} {:>10} {:>9} {:>9}  knobs",
        "frame", "measured", "estimate", "bound", "seconds", "check s"
    );
    let mut worst = f64::INFINITY;
    for n in names {
        let x = load(&a.join(&n));
        let y = load(&b.join(&n));
        let m = nerfpp::metrics::psnr(&x, &y, None).expect("same size");
        worst = worst.min(m);
        let stem = n.trim_end_matches(".png");
        let rec = frames.iter().find(|f| f["name"] == stem);
        let f = |k: &str| {
            rec.and_then(|r| r["estimate"][k].as_f64())
                .map_or("-".to_string(), |v| format!("{v:.2}"))
        };
        let g = |k: &str| {
            rec.and_then(|r| r[k].as_f64())
                .map_or("-".to_string(), |v| format!("{v:.3}"))
        };
        let knobs = rec.and_then(|r| r["flags"].as_str()).unwrap_or("-");
        println!(
            "{stem:<10} {m:>10.2} {:>10} {:>10} {:>9} {:>9}  {knobs}",
            f("psnr"),
            f("psnr_lower"),
            g("seconds"),
            g("check_seconds")
        );
    }
    println!("worst frame: {worst:.2} dB (8-bit frames)");
}
