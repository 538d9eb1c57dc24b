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
