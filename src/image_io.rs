//! Image output: 8-bit sRGB-agnostic PNG (values clamped to [0, 1]), written atomically.

use std::path::Path;

/// Encodes `rgb` (row-major, `width·height` pixels, linear values in [0, 1]) as PNG at `path`.
pub fn write_png(
    path: &Path,
    width: usize,
    height: usize,
    rgb: &[[f64; 3]],
) -> std::io::Result<()> {
    assert_eq!(rgb.len(), width * height, "pixel count");
    let mut bytes = Vec::with_capacity(width * height * 3);
    for p in rgb {
        for c in p {
            let v = if c.is_finite() {
                c.clamp(0.0, 1.0)
            } else {
                0.0
            };
            bytes.push((v * 255.0 + 0.5) as u8);
        }
    }
    let img = image::RgbImage::from_raw(width as u32, height as u32, bytes)
        .expect("buffer matches dimensions");
    let mut encoded = Vec::new();
    img.write_to(
        &mut std::io::Cursor::new(&mut encoded),
        image::ImageFormat::Png,
    )
    .map_err(std::io::Error::other)?;
    crate::io::write_atomic(path, &encoded)
}

/// Writes one float channel (`name`, e.g. "Z") as OpenEXR at `path`, atomically.
pub fn write_exr_channel(
    path: &Path,
    width: usize,
    height: usize,
    name: &str,
    data: &[f32],
) -> std::io::Result<()> {
    use exr::prelude::*;
    assert_eq!(data.len(), width * height, "pixel count");
    let channels = SpecificChannels::build()
        .with_channel(name)
        .with_pixel_fn(|p: Vec2<usize>| (data[p.1 * width + p.0],));
    let image = Image::from_channels((width, height), channels);
    let mut encoded = std::io::Cursor::new(Vec::new());
    image
        .write()
        .to_buffered(&mut encoded)
        .map_err(|e| std::io::Error::other(e.to_string()))?;
    crate::io::write_atomic(path, encoded.get_ref())
}

/// The most pixels of images one command decodes and holds ([`set_image_pixel_budget`] changes it):
/// 2^27, about 134 million (12 bytes each as linear RGB, 1.5 GiB). A training set is checked
/// against it from the images' headers before any is decoded; every image on its own too.
pub const DEFAULT_IMAGE_PIXELS: u64 = 1 << 27;

/// The most bytes an image file may have.
pub const MAX_IMAGE_FILE_BYTES: u64 = 1 << 30;

static PIXEL_BUDGET: std::sync::atomic::AtomicU64 =
    std::sync::atomic::AtomicU64::new(DEFAULT_IMAGE_PIXELS);

/// The pixel budget in force ([`DEFAULT_IMAGE_PIXELS`] unless a program set another).
pub fn image_pixel_budget() -> u64 {
    PIXEL_BUDGET.load(std::sync::atomic::Ordering::Relaxed)
}

/// Sets the pixel budget for this process (at least 1 pixel).
pub fn set_image_pixel_budget(pixels: u64) {
    PIXEL_BUDGET.store(pixels.max(1), std::sync::atomic::Ordering::Relaxed);
}

fn reader(path: &Path) -> Result<image::ImageReader<std::io::BufReader<std::fs::File>>, String> {
    let (f, len) = crate::io::bounded::open_regular(path).map_err(|e| e.to_string())?;
    if len > MAX_IMAGE_FILE_BYTES {
        return Err(format!(
            "{len} bytes: over the {MAX_IMAGE_FILE_BYTES} bytes an image file may have"
        ));
    }
    image::ImageReader::new(std::io::BufReader::new(f))
        .with_guessed_format()
        .map_err(|e| e.to_string())
}

/// An image file's width and height from its header (a regular file; nothing decoded).
pub fn image_dimensions(path: &Path) -> Result<(u32, u32), String> {
    reader(path)?
        .into_dimensions()
        .map_err(|e| format!("unreadable image: {e}"))
}

/// Why an image could not be had.
#[derive(Debug, thiserror::Error)]
pub enum ImageError {
    /// Not a readable image file (not a regular file, too large a file, a bad header or data).
    #[error("{0}")]
    Read(String),
    /// Over [`image_pixel_budget`], found from the header: nothing was decoded.
    #[error(
        "the image is {width}x{height}, {pixels} pixels, over the image budget of {budget} pixels"
    )]
    OverBudget {
        width: u32,
        height: u32,
        pixels: u64,
        budget: u64,
    },
}

/// Bounds on what the decoder allocates: four 16-bit channels of `pixels`, with room for its
/// own rows.
fn decoder_limits(pixels: u64, size: Option<(u32, u32)>) -> image::Limits {
    let mut limits = image::Limits::default();
    limits.max_alloc = Some(pixels.saturating_mul(8).saturating_add(64 << 20));
    if let Some((w, h)) = size {
        limits.max_image_width = Some(w);
        limits.max_image_height = Some(h);
    }
    limits
}

/// Decodes an image file (a regular file of at most [`MAX_IMAGE_FILE_BYTES`], at most
/// [`image_pixel_budget`] pixels, checked from its header before decoding; the decoder's own
/// allocations bounded likewise). The file is opened and its header read once.
pub fn read_image(path: &Path) -> Result<image::DynamicImage, ImageError> {
    use image::ImageDecoder as _;
    let budget = image_pixel_budget();
    let mut r = reader(path).map_err(ImageError::Read)?;
    r.limits(decoder_limits(budget, None));
    let unreadable = |e: image::ImageError| ImageError::Read(format!("unreadable image: {e}"));
    let mut decoder = r.into_decoder().map_err(unreadable)?;
    let (width, height) = decoder.dimensions();
    let pixels = width as u64 * height as u64;
    if pixels > budget {
        return Err(ImageError::OverBudget {
            width,
            height,
            pixels,
            budget,
        });
    }
    decoder
        .set_limits(decoder_limits(pixels, Some((width, height))))
        .map_err(unreadable)?;
    image::DynamicImage::from_decoder(decoder).map_err(unreadable)
}
