//! Every picture nerfpp writes, drawn from a fixed input as the commands draw it: not blank,
//! numbered axes (a log axis inside one decade included), and no text past the picture's edge
//! (each text's extent measured with the font it is drawn in). The probe's plot (`demo`'s
//! `fast.png`, `eval`'s `eval_fast.png`: PSNR to the images; `render`'s `plots/fast.png`: PSNR
//! to exact with the budget line), `bench --knobs`' plot, a run's `psnr.png`, `inspect`'s
//! `cameras.png` and the demo's contact sheet.
mod common;

use std::path::Path;

use nerfpp::plot::{self, Budget, CameraMark, Drawn, Point, Scatter, Series};

fn out(name: &str) -> std::path::PathBuf {
    common::tmp_dir("plots", name).join(format!("{name}.png"))
}

/// The checks every picture passes: it decodes at the size drawn, a font drew its text, at
/// least 2 % of its pixels are not white and it has more than three colours, and no text runs
/// past its edge.
fn check_picture(path: &Path, d: &Drawn) {
    assert!(
        d.has_font,
        "no TrueType font was found for {} (install fonts-dejavu-core, as .ci/install-deps does)",
        path.display()
    );
    let img = image::open(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .to_rgb8();
    assert_eq!((img.width(), img.height()), (d.width, d.height));
    let inked = img.pixels().filter(|p| p.0 != [255, 255, 255]).count();
    let share = inked as f64 / (img.width() * img.height()) as f64;
    assert!(
        share > 0.02,
        "{}: {:.1} % inked",
        path.display(),
        100.0 * share
    );
    let colours: std::collections::HashSet<[u8; 3]> = img.pixels().map(|p| p.0).collect();
    assert!(
        colours.len() > 3,
        "{}: {} colours",
        path.display(),
        colours.len()
    );
    let over = d.overflowing();
    assert!(
        over.is_empty(),
        "{}: text past the edge: {over:?}",
        path.display()
    );
}

/// At least `n` tick labels, each a number.
fn numbered(axis: &str, ticks: &[String], n: usize) {
    assert!(ticks.len() >= n, "{axis}: ticks {ticks:?}");
    for t in ticks {
        assert!(
            t.parse::<f64>().is_ok(),
            "{axis}: tick label {t:?} is not a number"
        );
    }
}

fn has_text(d: &Drawn, what: &str) {
    let all: String = d
        .texts
        .iter()
        .map(|t| t.text.as_str())
        .collect::<Vec<_>>()
        .join(" ");
    assert!(all.contains(what), "`{what}` not drawn; the texts: {all}");
}

/// The probe's sets as the CLI labels them, seconds within one decade (0.35 to 2.4 s).
fn probe_points(exact: f64) -> Vec<Point> {
    let sets = [
        (
            "early-stop 0.0001 empty-grid 32 adaptive 32 pixel-interp 0.08",
            0.35,
            47.9,
            true,
        ),
        (
            "early-stop 0.0001 empty-grid 32 adaptive 32",
            0.61,
            51.2,
            true,
        ),
        (
            "early-stop 0.0001 empty-grid 32 coarse-lattice",
            0.75,
            43.1,
            false,
        ),
        ("early-stop 0.0001 empty-grid 32", 1.1, 55.0, true),
        ("early-stop 0.0001", 1.6, 61.3, true),
        ("adaptive 16", 0.9, 38.2, false),
    ];
    let mut p = vec![Point {
        label: "exact render".into(),
        seconds: 2.4,
        value: exact,
        within_budget: None,
    }];
    p.extend(sets.iter().map(|(l, s, v, ok)| Point {
        label: l.to_string(),
        seconds: *s,
        value: *v,
        within_budget: Some(*ok),
    }));
    p
}

#[test]
fn the_probe_plot_against_exact_numbers_a_log_axis_inside_a_decade_and_draws_the_budget() {
    let path = out("fast_exact");
    let points = probe_points(f64::INFINITY);
    let s = Scatter {
        title: "synth96_tiny.safetensors on llvmpipe (LLVM 15.0.6, 256 bits), 96x72: the probe's knob sets, PSNR to the exact render against seconds per frame (2,048 probe rays)",
        x_label: "seconds per frame",
        y_label: "PSNR to the exact render (dB)",
        points: &points,
        chosen: Some((2, "the set the job starts with (the fastest within the budget)")),
        budget_line: Some(Budget {
            value: 45.0,
            label: "budget 45 dB",
            meaning: "the PSNR to the exact render every frame must keep",
        }),
        outside_budget: Some("outside the budget: under 45 dB PSNR to the exact render on the probe"),
    };
    let d = plot::scatter_png(&path, &s).expect("drawn");
    check_picture(&path, &d);
    numbered("seconds", &d.x_ticks, 3);
    numbered("PSNR", &d.y_ticks, 3);
    has_text(&d, "budget 45 dB");
    has_text(&d, "red, *: the set the job starts with");
    has_text(&d, "hollow: outside the budget");
    has_text(&d, "1 (∞)");
}

#[test]
fn the_probe_plot_against_the_images_and_the_knob_table_fit_their_legends() {
    // demo's fast.png and eval's eval_fast.png: PSNR to the images, no budget line.
    let path = out("fast_truth");
    let points = probe_points(24.05);
    let s = Scatter {
        title: "the bundled model on llvmpipe, 96x72: the probe's knob sets, PSNR to the images against seconds per view (3,456 probe rays)",
        x_label: "seconds per view",
        y_label: "PSNR to the images on the probe's pixels (dB)",
        points: &points,
        chosen: Some((1, "the set the job starts with (the fastest within the budget)")),
        budget_line: None,
        outside_budget: Some("outside the budget: under 45 dB PSNR to the exact render on the probe"),
    };
    let d = plot::scatter_png(&path, &s).expect("drawn");
    check_picture(&path, &d);
    numbered("seconds", &d.x_ticks, 3);
    numbered("PSNR", &d.y_ticks, 3);
    has_text(&d, "exact render");
    // bench --knobs: times over several decades, a budget line, nothing chosen.
    let path = out("bench_knobs");
    let knobs: Vec<Point> = [
        ("exact", 12.0, f64::INFINITY),
        ("--early-stop 1e-4", 7.5, 58.1),
        ("--empty-grid 32", 3.1, 49.5),
        ("--adaptive-samples 32", 0.8, 44.2),
        ("--mlp coopmat (fp16)", 0.09, 41.0),
    ]
    .iter()
    .map(|(l, s, v)| Point {
        label: l.to_string(),
        seconds: *s,
        value: *v,
        within_budget: None,
    })
    .collect();
    let s = Scatter {
        title: "llvmpipe (LLVM 15.0.6, 256 bits): each speed knob's PSNR to the fp32 exact render against its seconds per 48x36 frame",
        x_label: "seconds per frame",
        y_label: "PSNR to the fp32 exact render (dB)",
        points: &knobs,
        chosen: None,
        budget_line: Some(Budget {
            value: 45.0,
            label: "45 dB",
            meaning: "the PSNR to exact that --fast holds every frame to (--min-psnr)",
        }),
        outside_budget: None,
    };
    let d = plot::scatter_png(&path, &s).expect("drawn");
    check_picture(&path, &d);
    numbered("seconds", &d.x_ticks, 3);
    has_text(&d, "--mlp coopmat (fp16)");
}

#[test]
fn a_training_curve_numbers_both_y_axes() {
    let path = out("psnr");
    let test: Vec<(f64, f64)> = (0..30)
        .map(|i| (i as f64 * 60.0, 12.0 + (i as f64).sqrt() * 2.5))
        .collect();
    let train: Vec<(f64, f64)> = (0..300)
        .map(|i| (i as f64 * 6.0, 11.0 + (i as f64 / 10.0).sqrt() * 2.6))
        .collect();
    let lr: Vec<(f64, f64)> = (0..300)
        .map(|i| (i as f64 * 6.0, 5e-4 * 0.1f64.powf(i as f64 / 300.0)))
        .collect();
    let d = plot::curves_png(
        &path,
        "training run_cape_tiny_15min: test PSNR (a fixed subset of the first held-out view) and training PSNR against wall-clock seconds",
        ("wall-clock seconds of training", "PSNR (dB)"),
        &[
            Series { label: "training PSNR (last level, batch)".into(), points: train },
            Series { label: "test PSNR".into(), points: test },
        ],
        Some(&Series { label: "learning rate".into(), points: lr }),
    )
    .expect("drawn");
    check_picture(&path, &d);
    numbered("seconds", &d.x_ticks, 3);
    numbered("PSNR", &d.y_ticks, 3);
    assert!(
        d.y2_ticks.len() >= 2,
        "learning rate ticks {:?}",
        d.y2_ticks
    );
    has_text(&d, "learning rate (right axis, log scale)");
}

#[test]
fn the_camera_plot_has_scene_units_and_a_legend() {
    let path = out("cameras");
    let mut cams = Vec::new();
    for (split, n, r) in [
        ("train", 48, 0.8),
        ("test", 8, 0.75),
        ("camera_path", 24, 0.6),
    ] {
        for i in 0..n {
            let t = i as f64 / n as f64 * std::f64::consts::TAU;
            let c = [r * t.cos(), 0.1 * (3.0 * t).sin(), r * t.sin()];
            cams.push(CameraMark {
                split: split.into(),
                centre: c,
                forward: [-c[0] / r, -c[1], -c[2] / r],
            });
        }
    }
    let d = plot::cameras_png(
        &path,
        "cameras of synth96: 80 views, in the scene's units (the unit sphere is the foreground)",
        &cams,
    )
    .expect("drawn");
    check_picture(&path, &d);
    numbered("x", &d.x_ticks, 3);
    numbered("y", &d.y_ticks, 3);
    has_text(&d, "train: 48 cameras");
    has_text(&d, "the unit sphere");
}

#[test]
fn the_contact_sheet_fits_its_title_and_captions() {
    use nerfpp::contact_sheet::{self, Row};
    let path = out("sheet");
    let (w, h) = (96, 72);
    let tile = |v: f64| -> Vec<[f64; 3]> {
        (0..w * h)
            .map(|i| [v, (i % w) as f64 / w as f64, (i / w) as f64 / h as f64])
            .collect()
    };
    let rows: Vec<Row> = (0..4)
        .map(|i| Row {
            tiles: vec![tile(0.2), tile(0.3), tile(0.4), tile(0.0)],
            caption: format!("{i:04}: --fast 51.2 dB to exact (its check: 52.1 dB, bound 49.9); to the truth exact 24.05, --fast 24.03 dB, and a caption long enough to need shrinking {}", "x".repeat(60)),
        })
        .collect();
    let d = contact_sheet::write(
        &path,
        "the built-in scene's camera path, 4 of 24 frames at 96x72: the exact render, --fast, the exact ray-traced truth, and their difference",
        &["exact", "--fast", "ground truth", "|fast - exact| x50"],
        &rows,
        w,
        h,
        4,
    )
    .expect("drawn");
    check_picture(&path, &d);
    has_text(&d, "ground truth");
    assert_eq!(
        d.texts.len(),
        1 + 4 + 4,
        "title, column titles, captions: {:?}",
        d.texts
    );
}

/// `bench --compare`'s chart: a bar per report and case on a numbered log axis, the cases
/// named left of their groups, each bar's value at its end, the legend naming the machines.
#[test]
fn the_comparison_chart_numbers_its_axis_and_names_cases_and_machines() {
    let path = out("compare");
    let cases: Vec<String> = ["tiny exact", "tiny fast", "paper exact", "paper fast"]
        .map(String::from)
        .to_vec();
    let series = vec![
        (
            "mesa25: llvmpipe (LLVM 15.0.6, 256 bits), llvmpipe Mesa 25.0.7-2~bpo12+1 (LLVM 15.0.6)".to_string(),
            vec![2647.0, 5056.0, 25.0, 286.0],
        ),
        (
            "mesa26: llvmpipe (LLVM 19.1.7, 256 bits), llvmpipe Mesa 26.2.0 (LLVM 19.1.7)".to_string(),
            vec![3120.0, 6010.0, 41.0, 330.0],
        ),
    ];
    let d = plot::bars_png(
        &path,
        &plot::Bars {
            title: "nerfpp-render-suite v1: rays per second of each case, two reports side by side (the last level, as a render returns it)",
            value_label: "rays per second (log scale)",
            cases: &cases,
            series: &series,
        },
    )
    .expect("drawn");
    check_picture(&path, &d);
    numbered("rays per second", &d.x_ticks, 3);
    for c in &cases {
        has_text(&d, c);
    }
    has_text(&d, "mesa26: llvmpipe");
    has_text(&d, "2647");
    has_text(&d, "41");
}
