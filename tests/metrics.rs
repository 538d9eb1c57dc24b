//! PSNR and SSIM against values computed by scikit-image 0.26 on the fixture images
//! (`metrics_a.png`: a view of the built-in scene; `metrics_b.png`: it with seeded noise, shifted
//! one pixel): `structural_similarity(a, b, gaussian_weights=True, channel_axis=-1, data_range=1)`,
//! `peak_signal_noise_ratio(a, b, data_range=1)`; masked: PSNR over masked pixels, SSIM as the mean
//! of the full SSIM map over masked pixels inside the 5-pixel crop.

mod common;
use common::fixture;

fn load(name: &str) -> (usize, usize, Vec<[f64; 3]>) {
    let img = image::open(fixture(name))
        .expect("fixture decodes")
        .to_rgb8();
    let (w, h) = (img.width() as usize, img.height() as usize);
    (
        w,
        h,
        img.pixels()
            .map(|p| [0, 1, 2].map(|c| p[c] as f64 / 255.0))
            .collect(),
    )
}

#[test]
fn psnr_and_ssim_match_scikit_image() {
    let (w, h, a) = load("metrics_a.png");
    let (_, _, b) = load("metrics_b.png");
    let mask: Vec<bool> = image::open(fixture("metrics_mask.png"))
        .expect("mask")
        .to_luma8()
        .pixels()
        .map(|p| p[0] > 127)
        .collect();
    let ssim = nerfpp::metrics::ssim(&a, &b, w, h, None).expect("ssim");
    let psnr = nerfpp::metrics::psnr(&a, &b, None).unwrap();
    assert!((ssim - 0.3817766151764613).abs() < 1e-9, "ssim {ssim}");
    assert!((psnr - 18.107665584872944).abs() < 1e-9, "psnr {psnr}");
    let psnr_m = nerfpp::metrics::psnr(&a, &b, Some(&mask)).unwrap();
    let ssim_m = nerfpp::metrics::ssim(&a, &b, w, h, Some(&mask)).expect("ssim");
    assert!(
        (psnr_m - 12.925941887618267).abs() < 1e-9,
        "masked psnr {psnr_m}"
    );
    assert!(
        (ssim_m - 0.2809659374120291).abs() < 1e-9,
        "masked ssim {ssim_m}"
    );
    assert_eq!(nerfpp::metrics::psnr(&a, &a, None), Ok(f64::INFINITY));
    // Mismatched sizes are an error, not a NaN that a mean would swallow.
    assert_eq!(
        nerfpp::metrics::psnr(&a, &a[1..], None),
        Err(nerfpp::metrics::MetricError::Size {
            a: a.len(),
            b: a.len() - 1
        })
    );
    assert_eq!(
        nerfpp::metrics::psnr_for_report(f64::INFINITY),
        (nerfpp::metrics::PSNR_IDENTICAL_DB, true)
    );
    assert!((nerfpp::metrics::ssim(&a, &a, w, h, None).expect("ssim") - 1.0).abs() < 1e-12);
}
