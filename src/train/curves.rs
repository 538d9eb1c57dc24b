//! The training curves: `metrics.jsonl` read back into the test and training PSNR and the
//! learning rate, drawn as `psnr.png`.

/// Draws `psnr.png` from `metrics.jsonl`: test PSNR and the last level's training PSNR
/// against wall-clock seconds (resumed runs continue the clock of the run before). A plot that
/// cannot be drawn is a warning, not a reason to stop training.
pub fn draw_curves(metrics: &std::path::Path, png: &std::path::Path) {
    if let Err(e) = try_draw_curves(metrics, png) {
        log::warn!("cannot draw {}: {e}", png.display());
    }
}

/// The curves of [`draw_curves`] over the run's wall-clock seconds.
#[derive(Clone, Debug, Default)]
pub struct Curves {
    /// Training PSNR of the last level (the batch's), at most ~2,000 points.
    pub train: Vec<(f64, f64)>,
    pub test: Vec<(f64, f64)>,
    /// The learning rate of each step (as `train`, thinned).
    pub lr: Vec<(f64, f64)>,
}

/// Reads [`Curves`] from `metrics.jsonl`.
pub fn read_curves(metrics: &std::path::Path) -> std::io::Result<Curves> {
    use std::io::BufRead;
    let f = std::io::Cursor::new(crate::io::bounded::read_text(metrics)?);
    let mut c = Curves::default();
    let (mut offset, mut last) = (0.0, 0.0);
    for line in f.lines() {
        let Ok(v) = serde_json::from_str::<serde_json::Value>(&line?) else {
            continue; // a half-written last line
        };
        let Some(secs) = v["seconds"].as_f64() else {
            continue;
        };
        if secs < last {
            offset += last; // a resumed run's clock starts again
        }
        last = secs;
        let t = offset + secs;
        if let Some(p) = v["psnr"]
            .as_array()
            .and_then(|a| a.last())
            .and_then(|p| p.as_f64())
        {
            c.train.push((t, p));
        }
        if let Some(lr) = v["lr"].as_f64() {
            c.lr.push((t, lr));
        }
        if let Some(p) = v["test_psnr"].as_f64() {
            c.test.push((t, p));
        }
    }
    // At most ~2,000 points per curve: the mean of each run of steps.
    let thin = |pts: &[(f64, f64)]| -> Vec<(f64, f64)> {
        let k = pts.len().div_ceil(2000).max(1);
        pts.chunks(k)
            .map(|c| {
                let n = c.len() as f64;
                (
                    c.iter().map(|p| p.0).sum::<f64>() / n,
                    c.iter().map(|p| p.1).sum::<f64>() / n,
                )
            })
            .collect()
    };
    c.train = thin(&c.train);
    c.lr = thin(&c.lr);
    Ok(c)
}

fn try_draw_curves(metrics: &std::path::Path, png: &std::path::Path) -> Result<(), String> {
    let c = read_curves(metrics).map_err(|e| format!("{}: {e}", metrics.display()))?;
    let series = [
        crate::plot::Series {
            label: "training PSNR (last level, batch)".into(),
            points: c.train,
        },
        crate::plot::Series {
            label: "test PSNR".into(),
            points: c.test,
        },
    ];
    let lr = crate::plot::Series {
        label: "learning rate".into(),
        points: c.lr,
    };
    let run = png
        .parent()
        .and_then(|d| d.file_name())
        .map_or_else(|| "the run".into(), |n| n.to_string_lossy().into_owned());
    let title = format!(
        "training {run}: test PSNR (a fixed subset of the first held-out view) and training PSNR against wall-clock seconds"
    );
    crate::plot::curves_png(
        png,
        &title,
        ("wall-clock seconds of training", "PSNR (dB)"),
        &series,
        Some(&lr),
    )
    .map_err(|e| e.to_string())?;
    Ok(())
}
