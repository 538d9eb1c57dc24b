//! The pictures nerfpp writes (plotters, PNG): error against time ([`scatter`]: the probe's
//! and the knob table's), benchmark reports side by side ([`bars`]), curves against time ([`curves`]: a training run's PSNR), the cameras
//! of a capture ([`cameras`]), and the pieces they share: numbered axes ([`ticks`]), titles and
//! legends measured to fit the picture ([`Drawn`], what a test reads back).
//!
//! Text needs a TrueType font: the first of [`FONT_PATHS`] (or the one given to [`init_font`])
//! that exists is registered with plotters; without one the plot is drawn without text and the caller is
//! told so.

mod bars;
mod cameras;
mod curves;
pub(crate) mod layout;
mod scatter;
pub mod ticks;

pub use bars::{bars_png, Bars};
pub use cameras::{cameras_png, CameraMark};
pub use curves::{curves_png, Series};
pub use layout::{Drawn, TextBox};
pub use scatter::{pareto_front, scatter_png, Budget, Point, Scatter};

use std::path::Path;
use std::sync::OnceLock;

use plotters::prelude::*;

/// Fonts tried in order (DejaVu is Debian's `fonts-dejavu-core`, installed by `.ci/install-deps`).
pub const FONT_PATHS: &[&str] = &[
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
];

#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    #[error("cannot draw {path}: {reason}")]
    Draw { path: String, reason: String },
}

/// The error of drawing into `path`, for a reason.
pub(crate) fn draw_error(path: &Path) -> impl Fn(String) -> PlotError + '_ {
    move |reason| PlotError::Draw {
        path: path.display().to_string(),
        reason,
    }
}

/// Writes an RGB8 drawing buffer of `w`x`h` as the PNG `path`, atomically.
pub(crate) fn write_png(path: &Path, w: u32, h: u32, rgb: Vec<u8>) -> Result<(), PlotError> {
    let err = draw_error(path);
    let img = image::RgbImage::from_raw(w, h, rgb).ok_or_else(|| err("bad buffer".into()))?;
    let mut png = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .map_err(|e| err(e.to_string()))?;
    crate::io::write_atomic(path, &png).map_err(|e| err(e.to_string()))
}

/// A `w`x`h` picture on white, drawn by `draw` and written as the PNG `path`, atomically;
/// returns what `draw` recorded.
pub(crate) fn picture(
    path: &Path,
    (w, h): (u32, u32),
    draw: impl FnOnce(&layout::Area<'_>, &mut Drawn) -> Result<(), String>,
) -> Result<Drawn, PlotError> {
    let err = draw_error(path);
    let mut drawn = Drawn {
        width: w,
        height: h,
        has_font: font(),
        ..Default::default()
    };
    let mut rgb = vec![0u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
        draw(&root, &mut drawn).map_err(&err)?;
        root.present().map_err(|e| err(e.to_string()))?;
    }
    write_png(path, w, h, rgb)?;
    Ok(drawn)
}

static FONT: OnceLock<bool> = OnceLock::new();

/// Registers the plots' font with plotters: `path` first (where given), then [`FONT_PATHS`].
/// Only the first call (or the first plot, which makes it with `None`) decides; returns whether
/// a font was registered.
pub fn init_font(path: Option<&Path>) -> bool {
    *FONT.get_or_init(|| {
        let candidates = path
            .into_iter()
            .chain(FONT_PATHS.iter().map(|p| Path::new(*p)));
        for p in candidates {
            if let Ok(bytes) = crate::io::bounded::read(p, 64 << 20) {
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                if plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_ok() {
                    return true;
                }
            }
        }
        false
    })
}

pub(crate) fn font() -> bool {
    init_font(None)
}
