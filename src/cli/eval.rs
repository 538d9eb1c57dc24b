//! `nerfpp eval`: render each view of a split, compare with its image (PSNR, SSIM, masked
//! variants), seconds per image; a table on stdout and `eval.json`.

use std::time::Instant;

use anyhow::Context as _;
use indicatif::{ProgressBar, ProgressStyle};

use super::EvalArgs;
use nerfpp::model::Model;
use nerfpp::scene::formats::{self, ReadOptions};

/// Where `eval --fast` draws its probe's quality against time: beside the results JSON,
/// `NAME_fast.png` for `NAME.json`.
pub fn fast_plot_path(json: &std::path::Path) -> std::path::PathBuf {
    let stem = json
        .file_stem()
        .map_or_else(|| "eval".into(), |s| s.to_string_lossy().into_owned());
    json.with_file_name(format!("{stem}_fast.png"))
}

pub fn run(a: EvalArgs) -> anyhow::Result<()> {
    let model = a.tuning.with_samples(Model::load(&a.model)?)?;
    let bgc = match &a.background {
        Some(s) => super::parse_rgb("--background", s)?,
        None => model.config.background.colour().unwrap_or([1.0; 3]),
    };
    let views = eval_views(&a)?;
    let ctx = a.device.context()?;
    let mut opts = a.tuning.options(false, &model);
    opts.all_levels = false; // scores are the last level's
    let mut r = super::renderer(&ctx, &model, &opts)?;
    // --fast: the probe spreads over every view (up to fast::PROBE_FRAMES of them).
    let cams: Vec<_> = views.iter().map(|v| v.camera()).collect();
    // Its pixels are compared with the views' images too: the probe's error against the
    // truth, next to its time (eval_fast.png).
    let image_of = |i: usize| -> anyhow::Result<Vec<[f64; 3]>> {
        let img = views[i].image.as_ref().expect("retained above");
        let (_, _, px) = formats::nerfpp::load_rgb(img, bgc)?;
        Ok(px.iter().map(|p| p.map(f64::from)).collect())
    };
    let (opts, probe) = a
        .tuning
        .choose(&mut r, &cams, a.min_depth, opts, Some(&image_of))?;
    if let Some(p) = &probe {
        let plot = fast_plot_path(&a.json);
        let v = &views[0];
        let subject =
            super::tuning::plot_subject(Some(&a.model), &ctx.info().name, (v.width, v.height));
        super::tuning::write_probe_plot(
            &plot,
            p,
            (v.width * v.height, &subject),
            p.chosen,
            super::tuning::PlotAgainst::Truth,
        )?;
    }
    let mut evals = 0.0;
    if let Some(dir) = &a.images {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    let pb = ProgressBar::new(views.len() as u64);
    pb.set_style(
        ProgressStyle::with_template(
            "eval [{bar:40}] {pos}/{len} views {elapsed_precise} ETA {eta}",
        )
        .expect("template")
        .progress_chars("=> "),
    );
    let mut rows = Vec::new();
    let mut identical_views = 0usize;
    println!(
        "{:<16} {:>8} {:>8} {:>10} {:>10} {:>8}",
        "view", "PSNR", "SSIM", "PSNR(mask)", "SSIM(mask)", "s"
    );
    for v in &views {
        let (w, h, gt, mask) = load_truth(v, bgc)?;
        let t = Instant::now();
        let out = r
            .render(&v.camera().rays(a.min_depth), &opts)
            .with_context(|| format!("view `{}`", v.name))?;
        let secs = t.elapsed().as_secs_f64();
        evals += out.mlp_evals_per_ray() / views.len() as f64;
        let pred = &out.levels.last().expect("a level").rgb;
        let Scores {
            psnr,
            identical,
            ssim,
            psnr_masked: pm,
            ssim_masked: sm,
        } = scores(pred, &gt, mask.as_deref(), (w, h))
            .with_context(|| format!("view `{}`", v.name))?;
        identical_views += usize::from(identical);
        pb.suspend(|| {
            let f = |x: Option<f64>| x.map(|v| format!("{v:.4}")).unwrap_or_else(|| "-".into());
            println!(
                "{:<16} {psnr:>8.3} {ssim:>8.4} {:>10} {:>10} {secs:>8.2}",
                v.name,
                f(pm),
                f(sm)
            );
        });
        if let Some(dir) = &a.images {
            write_side_by_side(&dir.join(format!("{}.png", v.name)), w, h, &gt, pred)?;
        }
        rows.push(serde_json::json!({"view": v.name, "psnr": psnr, "identical": identical, "ssim": ssim, "psnr_masked": pm, "ssim_masked": sm, "seconds": secs}));
        pb.inc(1);
    }
    pb.finish_and_clear();
    let mean = |k: &str| -> Option<f64> {
        let v: Vec<f64> = rows.iter().filter_map(|r| r[k].as_f64()).collect();
        (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
    };
    if identical_views > 0 {
        println!(
            "{identical_views} view(s) equal the ground truth exactly (PSNR +∞): counted at {} dB",
            nerfpp::metrics::PSNR_IDENTICAL_DB
        );
    }
    let f = |x: Option<f64>| x.map(|v| format!("{v:.4}")).unwrap_or_else(|| "-".into());
    println!(
        "{:<16} {:>8} {:>8} {:>10} {:>10} {:>8}",
        "mean",
        f(mean("psnr")),
        f(mean("ssim")),
        f(mean("psnr_masked")),
        f(mean("ssim_masked")),
        f(mean("seconds"))
    );
    let j = serde_json::json!({
        "model": a.model.display().to_string(), "samples": model.config.cascade_samples, "data": a.data.display().to_string(), "split": a.split, "device": ctx.info().name,
        "numeric": opts.numeric.name(), "views": rows, "mlp_evals_per_ray": evals, "fast": probe,
        "views_identical": identical_views,
        "views_identical_doc": format!("views whose render equals the ground truth exactly (PSNR +∞): counted at {} dB in psnr and the mean", nerfpp::metrics::PSNR_IDENTICAL_DB),
        "mean": {"psnr": mean("psnr"), "ssim": mean("ssim"), "psnr_masked": mean("psnr_masked"), "ssim_masked": mean("ssim_masked"), "seconds": mean("seconds")},
    });
    nerfpp::io::write_atomic(&a.json, serde_json::to_string_pretty(&j)?.as_bytes())
        .with_context(|| format!("cannot write {}", a.json.display()))?;
    println!("-> {}", a.json.display());
    Ok(())
}

/// The views of `--split` that have an image, at most `--limit` of them.
fn eval_views(a: &EvalArgs) -> anyhow::Result<Vec<nerfpp::scene::dataset::View>> {
    let ds = formats::read(&a.data, formats::Format::Auto, &ReadOptions::default())?;
    let mut views = ds.splits.get(&a.split).cloned().with_context(|| {
        format!(
            "{}: no split `{}` (has: {})",
            a.data.display(),
            a.split,
            ds.splits.keys().cloned().collect::<Vec<_>>().join(", ")
        )
    })?;
    views.retain(|v| v.image.is_some());
    anyhow::ensure!(
        !views.is_empty(),
        "{}: split `{}` has no images to compare with",
        a.data.display(),
        a.split
    );
    if let Some(l) = a.limit {
        views.truncate(l);
    }
    Ok(views)
}

/// A view's image (composited on `bgc`) and mask, checked against its camera's size and
/// SSIM's window.
#[allow(clippy::type_complexity)]
fn load_truth(
    v: &nerfpp::scene::dataset::View,
    bgc: [f32; 3],
) -> anyhow::Result<(usize, usize, Vec<[f64; 3]>, Option<Vec<bool>>)> {
    let img = v.image.as_ref().expect("retained above");
    let (w, h, gt) = formats::nerfpp::load_rgb(img, bgc)?;
    anyhow::ensure!(
        (w, h) == (v.width, v.height),
        "{}: image is {w}x{h}, camera says {}x{}",
        img.display(),
        v.width,
        v.height
    );
    anyhow::ensure!(
        w >= nerfpp::metrics::SSIM_MIN_SIZE && h >= nerfpp::metrics::SSIM_MIN_SIZE,
        "{}: image is {w}x{h}; SSIM needs at least {m}x{m} pixels",
        img.display(),
        m = nerfpp::metrics::SSIM_MIN_SIZE
    );
    let gt: Vec<[f64; 3]> = gt.iter().map(|p| p.map(f64::from)).collect();
    let mask: Option<Vec<bool>> = match &v.mask {
        Some(m) => {
            let (mw, mh, px) = formats::nerfpp::load_rgb(m, [0.0; 3])?;
            anyhow::ensure!(
                (mw, mh) == (w, h),
                "{}: mask is {mw}x{mh}, its image {} is {w}x{h}",
                m.display(),
                img.display()
            );
            Some(px.iter().map(|p| p[0] > 0.5).collect())
        }
        None => None,
    };
    Ok((w, h, gt, mask))
}

/// `--images`: the truth, the render and their difference (x4) side by side.
fn write_side_by_side(
    p: &std::path::Path,
    w: usize,
    h: usize,
    gt: &[[f64; 3]],
    pred: &[[f64; 3]],
) -> anyhow::Result<()> {
    let mut side = vec![[0.0; 3]; 3 * w * h];
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            side[y * 3 * w + x] = gt[i];
            side[y * 3 * w + w + x] = pred[i];
            side[y * 3 * w + 2 * w + x] =
                [0, 1, 2].map(|c| (4.0 * (pred[i][c] - gt[i][c]).abs()).min(1.0));
        }
    }
    nerfpp::image_io::write_png(p, 3 * w, h, &side)
        .with_context(|| format!("cannot write {}", p.display()))
}

/// A view's scores against its image.
struct Scores {
    psnr: f64,
    /// The render equals the image exactly (PSNR +∞, counted at PSNR_IDENTICAL_DB).
    identical: bool,
    ssim: f64,
    psnr_masked: Option<f64>,
    ssim_masked: Option<f64>,
}

fn scores(
    pred: &[[f64; 3]],
    gt: &[[f64; 3]],
    mask: Option<&[bool]>,
    (w, h): (usize, usize),
) -> anyhow::Result<Scores> {
    use nerfpp::metrics::{psnr, psnr_for_report, ssim};
    let (p, identical) = psnr_for_report(psnr(pred, gt, None)?);
    let (pm, sm) = match mask {
        Some(m) => (
            Some(psnr_for_report(psnr(pred, gt, Some(m))?).0),
            Some(ssim(pred, gt, w, h, Some(m))?),
        ),
        None => (None, None),
    };
    Ok(Scores {
        psnr: p,
        identical,
        ssim: ssim(pred, gt, w, h, None)?,
        psnr_masked: pm,
        ssim_masked: sm,
    })
}
