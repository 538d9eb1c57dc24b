//! A contact sheet: a few frames as rows of equally sized tiles (e.g. exact | `--fast` | ground
//! truth | |fast − exact| magnified), each scaled up by a whole factor (nearest neighbour, so
//! every rendered pixel stays visible), titled per column, and captioned per row — the
//! picture a person reads at a glance. Text needs a font ([`crate::plot`]); without one the
//! tiles are drawn alone and the caller is told so.

use std::path::Path;

use plotters::prelude::*;

use crate::plot::layout::{fit_line, text};
use crate::plot::{draw_error, font, write_png, Drawn, PlotError};

/// One row: its tiles (each `width`×`height` linear RGB in [0, 1], row-major) and a caption.
#[derive(Clone, Debug)]
pub struct Row {
    pub tiles: Vec<Vec<[f64; 3]>>,
    pub caption: String,
}

/// The absolute difference `|a − b|` per channel, times `gain`, clamped to [0, 1]: a tile
/// that shows where two renders differ (gain 10: a difference of 0.01 shows as 0.1).
pub fn difference(a: &[[f64; 3]], b: &[[f64; 3]], gain: f64) -> Vec<[f64; 3]> {
    a.iter()
        .zip(b)
        .map(|(p, q)| [0, 1, 2].map(|c| ((p[c] - q[c]).abs() * gain).clamp(0.0, 1.0)))
        .collect()
}

const PAD: u32 = 8;
/// The title's band, then the column titles' (together the header).
const TITLE: u32 = 30;
const HEADER: u32 = TITLE + 26;
const CAPTION: u32 = 24;

/// Draws `rows` under `title` and the column titles `columns` into the PNG `path`, written
/// atomically: tiles of `width`×`height` scaled by `scale` (≥ 1). Every row needs one tile per
/// column, of that size. Texts shrink to fit the sheet's width (cut short with an ellipsis at
/// 10 points). Returns what was drawn (whether there is text: a font was found; every text's box).
pub fn write(
    path: &Path,
    title: &str,
    columns: &[&str],
    rows: &[Row],
    width: usize,
    height: usize,
    scale: u32,
) -> Result<Drawn, PlotError> {
    let err = draw_error(path);
    let scale = scale.max(1);
    for (i, r) in rows.iter().enumerate() {
        if r.tiles.len() != columns.len() || r.tiles.iter().any(|t| t.len() != width * height) {
            return Err(err(format!(
                "row {i}: {} tiles for {} columns, each needs {width}x{height} pixels",
                r.tiles.len(),
                columns.len()
            )));
        }
    }
    let (tw, th) = (width as u32 * scale, height as u32 * scale);
    let w = PAD + columns.len() as u32 * (tw + PAD);
    let h = HEADER + rows.len() as u32 * (th + CAPTION + PAD);
    if columns.is_empty() || rows.is_empty() || w > 16384 || h > 16384 {
        return Err(err(format!(
            "a sheet of {} rows of {} tiles of {tw}x{th} pixels",
            rows.len(),
            columns.len()
        )));
    }
    let mut rgb = vec![255u8; (w * h * 3) as usize];
    for (ri, row) in rows.iter().enumerate() {
        let y0 = HEADER + ri as u32 * (th + CAPTION + PAD);
        for (ci, tile) in row.tiles.iter().enumerate() {
            let x0 = PAD + ci as u32 * (tw + PAD);
            for y in 0..th {
                for x in 0..tw {
                    let p = tile[(y / scale) as usize * width + (x / scale) as usize];
                    let o = (((y0 + y) * w + x0 + x) * 3) as usize;
                    for c in 0..3 {
                        rgb[o + c] = (p[c].clamp(0.0, 1.0) * 255.0 + 0.5) as u8;
                    }
                }
            }
        }
    }
    let mut drawn = Drawn {
        width: w,
        height: h,
        has_font: font(),
        ..Default::default()
    };
    if drawn.has_font {
        let root = BitMapBackend::with_buffer(&mut rgb, (w, h)).into_drawing_area();
        let full = w - 2 * PAD;
        let (t, z) = fit_line(&root, title, full, &[18, 16, 14, 12, 10]);
        text(&root, &mut drawn, &t, (PAD as i32, 6), z, BLACK).map_err(&err)?;
        for (ci, column) in columns.iter().enumerate() {
            let x = (PAD + ci as u32 * (tw + PAD)) as i32;
            let (t, z) = fit_line(&root, column, tw, &[16, 14, 12, 10]);
            text(&root, &mut drawn, &t, (x, TITLE as i32 + 4), z, BLACK).map_err(&err)?;
        }
        for (ri, row) in rows.iter().enumerate() {
            let y = (HEADER + ri as u32 * (th + CAPTION + PAD) + th + 4) as i32;
            let (t, z) = fit_line(&root, &row.caption, full, &[14, 13, 12, 11, 10]);
            text(&root, &mut drawn, &t, (PAD as i32, y), z, BLACK).map_err(&err)?;
        }
        root.present().map_err(|e| err(e.to_string()))?;
    }
    write_png(path, w, h, rgb)?;
    Ok(drawn)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Tiles land where the layout puts them, scaled pixel for pixel; a row with a missing
    /// tile or a tile of the wrong size is an error naming the row.
    #[test]
    fn tiles_are_placed_scaled_and_checked() {
        let dir = std::env::temp_dir().join(format!("nerfpp-sheet-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let path = dir.join("sheet.png");
        let (w, h) = (3, 2);
        let red = vec![[1.0, 0.0, 0.0]; w * h];
        let mut blue = vec![[0.0, 0.0, 1.0]; w * h];
        blue[w * h - 1] = [0.0, 1.0, 0.0];
        let row = Row {
            tiles: vec![red.clone(), blue.clone()],
            caption: "frame 0".into(),
        };
        write(&path, "t", &["a", "b"], &[row.clone(), row], w, h, 4).expect("drawn");
        let img = image::open(&path).expect("a PNG").to_rgb8();
        let (tw, th) = (w as u32 * 4, h as u32 * 4);
        assert_eq!(img.width(), PAD + 2 * (tw + PAD));
        assert_eq!(img.height(), HEADER + 2 * (th + CAPTION + PAD));
        let at = |x: u32, y: u32| img.get_pixel(x, y).0;
        assert_eq!(at(PAD, HEADER), [255, 0, 0]);
        let x1 = PAD + tw + PAD;
        assert_eq!(at(x1, HEADER), [0, 0, 255]);
        // The last pixel of the second tile, scaled: a 4x4 block.
        for d in 0..4 {
            assert_eq!(at(x1 + tw - 1 - d, HEADER + th - 1 - d), [0, 255, 0]);
        }
        let bad = Row {
            tiles: vec![red],
            caption: String::new(),
        };
        let e = write(&path, "t", &["a", "b"], &[bad], w, h, 4).unwrap_err();
        assert!(e.to_string().contains("row 0"), "{e}");
        std::fs::remove_dir_all(&dir).expect("cleaned up");
        assert_eq!(
            difference(&[[0.5, 0.5, 0.5]], &[[0.25, 0.5, 1.0]], 2.0),
            vec![[0.5, 0.0, 1.0]]
        );
    }
}
