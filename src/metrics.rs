//! Image metrics on [0, 1] RGB: PSNR, and the Gaussian-window SSIM of NeRF papers (11x11 window,
//! σ = 1.5, K1 = 0.01, K2 = 0.03, data range 1), computed as scikit-image's
//! `structural_similarity(a, b, gaussian_weights=True, channel_axis=-1, data_range=1)`:
//! separable Gaussian filtering with `reflect` (edge-repeating) borders, sample-covariance
//! correction `N/(N−1)` with N = 121, mean over the map cropped by 5 pixels, then over channels.
//! Masked variants average only over pixels whose mask is set.

/// Why two images cannot be compared.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum MetricError {
    #[error("the images have {a} and {b} pixels")]
    Size { a: usize, b: usize },
    #[error("the mask has {mask} pixels, the image {image}")]
    Mask { mask: usize, image: usize },
    #[error("SSIM needs images of at least 11x11 pixels (its window), this one is {w}x{h}")]
    TooSmall { w: usize, h: usize },
}

/// The smallest width and height [`ssim`] takes.
pub const SSIM_MIN_SIZE: usize = 11;

fn check(a: usize, b: usize, mask: Option<&[bool]>) -> Result<(), MetricError> {
    if a != b {
        return Err(MetricError::Size { a, b });
    }
    match mask {
        Some(m) if m.len() != a => Err(MetricError::Mask {
            mask: m.len(),
            image: a,
        }),
        _ => Ok(()),
    }
}

/// PSNR in dB over all pixels (or those with `mask[i]`); +∞ for identical images.
/// Largest absolute difference of any channel of any pixel (0 for empty images; pairs beyond
/// the shorter image are not compared).
pub fn max_abs_error(a: &[[f64; 3]], b: &[[f64; 3]]) -> f64 {
    a.iter()
        .zip(b)
        .flat_map(|(x, y)| (0..3).map(move |c| (x[c] - y[c]).abs()))
        .fold(0.0, f64::max)
}

/// Images of different sizes (or a mask of another size) are an error, never a NaN.
pub fn psnr(a: &[[f64; 3]], b: &[[f64; 3]], mask: Option<&[bool]>) -> Result<f64, MetricError> {
    check(a.len(), b.len(), mask)?;
    Ok(psnr_unchecked(a, b, mask))
}

/// The PSNR reports give identical images (whose PSNR is +∞, which JSON cannot hold): that of
/// a mean squared error of 1e-10, above any two 8- or 16-bit images that differ.
pub const PSNR_IDENTICAL_DB: f64 = 100.0;

/// `psnr` as a report holds it: +∞ (identical images) becomes [`PSNR_IDENTICAL_DB`], with
/// `true` saying so.
pub fn psnr_for_report(psnr: f64) -> (f64, bool) {
    if psnr == f64::INFINITY {
        (PSNR_IDENTICAL_DB, true)
    } else {
        (psnr, false)
    }
}

fn psnr_unchecked(a: &[[f64; 3]], b: &[[f64; 3]], mask: Option<&[bool]>) -> f64 {
    let (mut se, mut n) = (0.0, 0usize);
    for (i, (x, y)) in a.iter().zip(b).enumerate() {
        if mask.map(|m| m[i]).unwrap_or(true) {
            se += (0..3).map(|c| (x[c] - y[c]).powi(2)).sum::<f64>();
            n += 3;
        }
    }
    if n == 0 {
        return f64::NAN;
    }
    -10.0 * (se / n as f64).log10()
}

fn gaussian_kernel() -> Vec<f64> {
    let (sigma, r) = (1.5f64, 5i64); // radius = int(truncate·σ + 0.5) with truncate = 3.5
    let k: Vec<f64> = (-r..=r)
        .map(|x| (-(x * x) as f64 / (2.0 * sigma * sigma)).exp())
        .collect();
    let s: f64 = k.iter().sum();
    k.into_iter().map(|v| v / s).collect()
}

/// Separable Gaussian filter with scipy's `reflect` border (d c b a | a b c d | d c b a).
fn filter(img: &[f64], w: usize, h: usize, k: &[f64]) -> Vec<f64> {
    let r = (k.len() / 2) as i64;
    let refl = |i: i64, n: i64| -> usize {
        let period = 2 * n;
        let m = i.rem_euclid(period);
        (if m < n { m } else { period - 1 - m }) as usize
    };
    let mut tmp = vec![0.0; w * h];
    for y in 0..h {
        for x in 0..w {
            tmp[y * w + x] = (0..k.len())
                .map(|j| k[j] * img[y * w + refl(x as i64 + j as i64 - r, w as i64)])
                .sum();
        }
    }
    let mut out = vec![0.0; w * h];
    for y in 0..h {
        for x in 0..w {
            out[y * w + x] = (0..k.len())
                .map(|j| k[j] * tmp[refl(y as i64 + j as i64 - r, h as i64) * w + x])
                .sum();
        }
    }
    out
}

/// Mean SSIM over channels (masked: over cropped pixels with `mask[i]`).
pub fn ssim(
    a: &[[f64; 3]],
    b: &[[f64; 3]],
    w: usize,
    h: usize,
    mask: Option<&[bool]>,
) -> Result<f64, MetricError> {
    check(a.len(), w.saturating_mul(h), None)?;
    check(b.len(), a.len(), mask)?;
    if w < SSIM_MIN_SIZE || h < SSIM_MIN_SIZE {
        return Err(MetricError::TooSmall { w, h });
    }
    let k = gaussian_kernel();
    let (c1, c2) = ((0.01f64).powi(2), (0.03f64).powi(2));
    let cov_norm = 121.0 / 120.0;
    let pad = 5;
    let mut total = 0.0;
    for c in 0..3 {
        let x: Vec<f64> = a.iter().map(|p| p[c]).collect();
        let y: Vec<f64> = b.iter().map(|p| p[c]).collect();
        let xx: Vec<f64> = x.iter().map(|v| v * v).collect();
        let yy: Vec<f64> = y.iter().map(|v| v * v).collect();
        let xy: Vec<f64> = x.iter().zip(&y).map(|(p, q)| p * q).collect();
        let (ux, uy) = (filter(&x, w, h, &k), filter(&y, w, h, &k));
        let (uxx, uyy, uxy) = (
            filter(&xx, w, h, &k),
            filter(&yy, w, h, &k),
            filter(&xy, w, h, &k),
        );
        let (mut sum, mut n) = (0.0, 0usize);
        for yy_ in pad..h - pad {
            for xx_ in pad..w - pad {
                let i = yy_ * w + xx_;
                if !mask.map(|m| m[i]).unwrap_or(true) {
                    continue;
                }
                let vx = cov_norm * (uxx[i] - ux[i] * ux[i]);
                let vy = cov_norm * (uyy[i] - uy[i] * uy[i]);
                let vxy = cov_norm * (uxy[i] - ux[i] * uy[i]);
                let s = ((2.0 * ux[i] * uy[i] + c1) * (2.0 * vxy + c2))
                    / ((ux[i] * ux[i] + uy[i] * uy[i] + c1) * (vx + vy + c2));
                sum += s;
                n += 1;
            }
        }
        total += if n > 0 { sum / n as f64 } else { f64::NAN };
    }
    Ok(total / 3.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn small_or_mismatched_images_are_errors_not_panics() {
        let img = vec![[0.5; 3]; 8 * 8];
        assert_eq!(
            ssim(&img, &img, 8, 8, None),
            Err(MetricError::TooSmall { w: 8, h: 8 })
        );
        let big = vec![[0.5; 3]; 12 * 12];
        assert!(matches!(
            ssim(&big, &img, 12, 12, None),
            Err(MetricError::Size { .. })
        ));
        let mask = vec![true; 10];
        assert!(matches!(
            ssim(&big, &big, 12, 12, Some(&mask)),
            Err(MetricError::Mask { .. })
        ));
        assert!(matches!(
            psnr(&big, &big, Some(&mask)),
            Err(MetricError::Mask { .. })
        ));
        assert!(matches!(
            psnr(&big, &img, None),
            Err(MetricError::Size { .. })
        ));
        assert!((ssim(&big, &big, 12, 12, None).unwrap() - 1.0).abs() < 1e-12);
    }
}
