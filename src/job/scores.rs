//! A view's scores against its image (PSNR, SSIM, their masked variants) and their means, as
//! an evaluation reports them.

use super::JobError;

/// A view's scores against its image.
#[derive(Clone, Debug, serde::Serialize)]
pub struct ViewScores {
    pub view: String,
    pub psnr: f64,
    /// The render equals the image exactly (PSNR +∞, counted at
    /// [`crate::metrics::PSNR_IDENTICAL_DB`]).
    pub identical: bool,
    pub ssim: f64,
    pub psnr_masked: Option<f64>,
    pub ssim_masked: Option<f64>,
    pub seconds: f64,
}

/// The means over the views (the masked ones over the views with a mask).
#[derive(Clone, Debug, serde::Serialize)]
pub struct Means {
    pub psnr: Option<f64>,
    pub ssim: Option<f64>,
    pub psnr_masked: Option<f64>,
    pub ssim_masked: Option<f64>,
    pub seconds: Option<f64>,
}

impl Means {
    /// The means of `rows`.
    pub fn of(rows: &[ViewScores]) -> Self {
        let mean_of = |f: &dyn Fn(&ViewScores) -> Option<f64>| -> Option<f64> {
            let v: Vec<f64> = rows.iter().filter_map(f).collect();
            (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
        };
        Means {
            psnr: mean_of(&|r| Some(r.psnr)),
            ssim: mean_of(&|r| Some(r.ssim)),
            psnr_masked: mean_of(&|r| r.psnr_masked),
            ssim_masked: mean_of(&|r| r.ssim_masked),
            seconds: mean_of(&|r| Some(r.seconds)),
        }
    }
}

/// The scores of the render `pred` of `view` (`w`x`h`, rendered in `seconds`) against its
/// image `gt`, masked where `mask` is given.
pub fn scores(
    view: &str,
    pred: &[[f64; 3]],
    gt: &[[f64; 3]],
    mask: Option<&[bool]>,
    (w, h): (usize, usize),
    seconds: f64,
) -> Result<ViewScores, JobError> {
    use crate::metrics::{psnr, psnr_for_report, ssim};
    let (p, identical) = psnr_for_report(psnr(pred, gt, None)?);
    let (pm, sm) = match mask {
        Some(m) => (
            Some(psnr_for_report(psnr(pred, gt, Some(m))?).0),
            Some(ssim(pred, gt, w, h, Some(m))?),
        ),
        None => (None, None),
    };
    Ok(ViewScores {
        view: view.into(),
        psnr: p,
        identical,
        ssim: ssim(pred, gt, w, h, None)?,
        psnr_masked: pm,
        ssim_masked: sm,
        seconds,
    })
}
