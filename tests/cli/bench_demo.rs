//! The error-against-time commands through the CLI: `bench --knobs` (its knob table, plot
//! and stage table) and `demo` (the exact and checked `--fast` passes, contact sheet, plots).

use super::*;

fn j_stages(json: &std::path::Path) -> Vec<serde_json::Value> {
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(json).expect("bench.json")).expect("json");
    j["stages"].as_array().expect("stages").clone()
}

#[test]
fn bench_knob_table_reports_error_next_to_time() {
    let Some(ctx) = gpu() else { return };
    // Devices with a cooperative-matrix shape get two more rows (portable vs coopmat).
    let coop_rows = if nerfpp::nerf::coopmat::choose_shape(ctx.info()).is_some() {
        2
    } else {
        0
    };
    drop(ctx);
    let dir = tmp("bench");
    let json = dir.join("bench.json");
    let out = run_ok(&[
        "bench",
        "--preset",
        "tiny",
        "--rays",
        "64",
        "--repeats",
        "1",
        "--knobs",
        "--knob-width",
        "12",
        "--knob-height",
        "12",
        "--empty-grid",
        "16",
        "--json",
        json.to_str().expect("utf8"),
        "--plot",
        dir.join("knobs.png").to_str().expect("utf8"),
    ]);
    assert!(
        out.contains("seeded random weights") && out.contains("PSNR to ref"),
        "{out}"
    );
    // The error-vs-time plot is a real PNG of the documented size.
    let plot = image::open(dir.join("knobs.png")).expect("plot PNG");
    assert_eq!((plot.width(), plot.height()), (1100, 700));
    assert_stages(&out, &json);
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).expect("bench.json")).expect("json");
    let rows = j["knobs"].as_array().expect("knobs");
    // (The tile rows — smallest, and the CPU and GPU defaults — leave out the device's own
    // default shape: the rows before them ran it.)
    assert_eq!(rows.len(), 27 + coop_rows);
    assert_approximation_rows(rows);
    assert!(j["mlp_unroll"].as_u64().expect("unroll") >= 1, "{j}");
    // The arithmetic ceiling the MLP rate is read against, and the last-level-only rate.
    assert!(
        j["alu_ceiling"]["gflops"].as_f64().expect("ceiling") > 0.0,
        "{j}"
    );
    assert!(
        j["throughput_last_level"]["rays_per_s"]
            .as_f64()
            .expect("rays/s")
            > 0.0
    );
    assert!(
        out.contains("ceiling") && out.contains("last level"),
        "{out}"
    );
    let model_row = rows
        .iter()
        .find(|r| r["knob"].as_str().expect("name").ends_with("(model)"))
        .expect("model row");
    for r in rows {
        assert!(
            r["seconds"].as_f64().expect("s") > 0.0
                && r["max_abs_error"].as_f64().expect("err").is_finite(),
            "{r}"
        );
        let name = r["knob"].as_str().expect("name");
        if name.starts_with("tile")
            || name.starts_with("MLP tile")
            || name.starts_with("numeric official")
            || name.starts_with("bg pdf mirrored")
            || name.starts_with("last level only")
        {
            assert_eq!(
                r["max_abs_error"], model_row["max_abs_error"],
                "{name}: must not change the result"
            );
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// The README's main job: `nerfpp demo` renders the built-in scene's path with the bundled
/// model and evaluates it against the exact ground truth. The bundled model must have learnt
/// the scene: its mean PSNR beats the best constant image (each frame's mean colour) by 3 dB.
#[test]
fn demo_renders_the_path_and_evaluates_against_exact_ground_truth() {
    if gpu().is_none() {
        return;
    }
    let dir = tmp("demo");
    let out = run_ok(&[
        "demo",
        "--frames",
        "3",
        "--out",
        dir.to_str().expect("utf8"),
    ]);
    assert!(
        out.contains("--fast") && out.contains("PSNR") && out.contains("frames"),
        "{out}"
    );
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("demo.json")).expect("demo.json"))
            .expect("json");
    let frames = j["frames"].as_array().expect("frames");
    assert_eq!(frames.len(), 3);
    let mut constant = 0.0;
    for f in frames {
        let name = f["name"].as_str().expect("name");
        let img = image::open(dir.join("frames").join(format!("{name}.png"))).expect("frame");
        let gt = image::open(dir.join("ground_truth").join(format!("{name}.png")))
            .expect("truth")
            .to_rgb8();
        assert_eq!((img.width(), img.height()), (gt.width(), gt.height()));
        let px: Vec<[f64; 3]> = gt.pixels().map(|p| p.0.map(|c| c as f64 / 255.0)).collect();
        let mean = [0, 1, 2].map(|c| px.iter().map(|p| p[c]).sum::<f64>() / px.len() as f64);
        constant += nerfpp::metrics::psnr(&vec![mean; px.len()], &px, None).unwrap() / 3.0;
    }
    let psnr = j["mean_psnr"].as_f64().expect("psnr");
    let ssim = j["mean_ssim"].as_f64().expect("ssim");
    eprintln!("demo: mean PSNR {psnr:.2} dB (constant image {constant:.2} dB), SSIM {ssim:.3}");
    assert!(
        psnr > constant + 3.0,
        "demo PSNR {psnr:.2} vs constant image {constant:.2}"
    );
    assert!(ssim.is_finite() && ssim > 0.0);
    // The --fast pass beside it: its own frames, no more MLP work than the exact pass, a
    // probe that kept its choice within the budget, and the ground-truth PSNR close to exact's.
    let (exact, fast) = (&j["exact"], &j["fast"]);
    for f in fast["frames"].as_array().expect("fast frames") {
        let name = f["name"].as_str().expect("name");
        image::open(dir.join("frames_fast").join(format!("{name}.png"))).expect("fast frame");
    }
    let evals = |p: &serde_json::Value| p["mlp_evals_per_ray"].as_f64().expect("evals");
    assert!(evals(fast) <= evals(exact), "{j}");
    let chosen = j["probe"]["chosen_flags"].as_str().expect("chosen");
    let rows = j["probe"]["rows"].as_array().expect("rows");
    assert!(
        chosen == "exact"
            || rows
                .iter()
                .any(|r| r["flags"] == chosen && r["within_budget"] == true),
        "{j}"
    );
    let loss =
        exact["mean_psnr"].as_f64().expect("psnr") - fast["mean_psnr"].as_f64().expect("psnr");
    assert!(
        loss.abs() < 0.5,
        "--fast moved the PSNR to the truth by {loss:.3} dB"
    );
    // Every --fast frame checked itself (a set and its estimate, or the exact render), the
    // totals say how many fell back, and the probe's rows carry their PSNR to the truth.
    for f in fast["frames"].as_array().expect("fast frames") {
        let c = &f["check"];
        assert!(c["flags"].is_string(), "{f}");
        assert!(
            c["flags"] == "exact" || c["estimate"]["psnr_lower"].as_f64().is_some(),
            "{f}"
        );
    }
    assert_eq!(j["checked"]["frames"], 3, "{j}");
    assert!(j["probe"]["exact_psnr_to_truth"].as_f64().is_some(), "{j}");
    assert!(
        rows.iter().all(|r| r["psnr_to_truth"].as_f64().is_some()),
        "{j}"
    );
    // The pictures: a contact sheet of the 3 frames (one row each, four tiles wide, each tile
    // scaled up to about 400 pixels wide) and the quality-against-time plot.
    let sheet = image::open(dir.join("contact_sheet.png")).expect("contact sheet");
    let first = frames[0]["name"].as_str().expect("name");
    let frame0 = image::open(dir.join("frames").join(format!("{first}.png"))).expect("frame");
    let scale = (400 / frame0.width()).clamp(1, 8);
    assert!(
        sheet.width() >= 4 * scale * frame0.width()
            && sheet.height() >= 3 * scale * frame0.height(),
        "{}x{}",
        sheet.width(),
        sheet.height()
    );
    image::open(dir.join("fast.png")).expect("quality against time");
    let _ = std::fs::remove_dir_all(&dir);
}

/// Per-stage GPU times from timestamp queries: every dispatch of both levels is listed, and
/// the stages account for the render's wall time (within the host share).
fn assert_stages(out: &str, json: &std::path::Path) {
    assert!(out.contains("GPU time per stage"), "{out}");
    let stages = j_stages(json);
    for want in [
        "L0 sample_fg",
        "L0 mlp_fwd_fg",
        "L0 mlp_fwd_bg",
        "L1 mlp_fwd_fg",
        "L1 composite_fwd",
    ] {
        let s = stages
            .iter()
            .find(|s| s["stage"] == want)
            .unwrap_or_else(|| panic!("stage {want} missing: {stages:?}"));
        assert!(s["seconds"].as_f64().expect("s") > 0.0, "{want}");
    }
    let share: f64 = stages
        .iter()
        .map(|s| s["share"].as_f64().expect("share"))
        .sum();
    assert!((share - 1.0).abs() < 0.05, "stage shares sum to {share}");
}

/// The approximation rows: per-ray importance counts evaluate fewer fine samples than the
/// model's exact last level; the density lattice leaves the coarse foreground MLP out; the
/// `--fast` row stays within 40 dB of exact.
fn assert_approximation_rows(rows: &[serde_json::Value]) {
    // Per-ray importance counts: fewer fine samples evaluated than the exact last level's.
    let exact_fine = |r: &serde_json::Value| {
        let e = &r["mlp_evals_per_ray"];
        e[e.as_array().expect("levels").len() - 1][0]
            .as_f64()
            .expect("fine fg")
    };
    let model_fine = exact_fine(
        rows.iter()
            .find(|r| r["knob"].as_str().expect("name").ends_with("(model)"))
            .expect("model row"),
    );
    let counts: Vec<&serde_json::Value> = rows
        .iter()
        .filter(|r| {
            r["knob"]
                .as_str()
                .expect("name")
                .contains("per-ray importance counts")
        })
        .collect();
    assert_eq!(counts.len(), 3);
    for r in counts {
        assert!(exact_fine(r) < model_fine, "{r} against {model_fine}");
    }
    // The coarse level's density lattice: no coarse foreground MLP work, the rest evaluated.
    let lattice = rows
        .iter()
        .find(|r| {
            r["knob"]
                .as_str()
                .expect("name")
                .contains("density lattice")
        })
        .expect("density lattice row");
    let evals = &lattice["mlp_evals_per_ray"];
    assert_eq!(evals[0][0].as_f64(), Some(0.0), "{lattice}");
    assert!(evals[1][0].as_f64().expect("fine fg") > 0.0, "{lattice}");
    assert!(
        lattice["psnr_to_exact"].as_f64().expect("psnr").is_finite(),
        "{lattice}"
    );
    let fast = rows
        .iter()
        .find(|r| {
            r["knob"]
                .as_str()
                .expect("name")
                .starts_with("fast: the probe's choice")
        })
        .expect("--fast row");
    assert!(
        fast["psnr_to_exact"].as_f64().expect("psnr") >= 40.0,
        "{fast}"
    );
}
