//! Grouped horizontal bars on a logarithmic axis: one group per case, one bar per series (a
//! machine's report), each bar's value written at its end — the benchmark comparison's chart.

use std::path::Path;

use plotters::prelude::*;

use super::layout::{self, Drawn};
use super::ticks::{log_ticks, tick_label};
use super::PlotError;

/// A chart of `cases` (the groups, top to bottom) by `series` (label, one value per case;
/// NaN or non-positive: no bar).
pub struct Bars<'a> {
    pub title: &'a str,
    /// The value axis' label, its unit included.
    pub value_label: &'a str,
    pub cases: &'a [String],
    pub series: &'a [(String, Vec<f64>)],
}

const COLOURS: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
];

/// Draws `b` into the PNG `path` (1100 pixels wide, 700 high), written atomically.
pub fn bars_png(path: &Path, b: &Bars<'_>) -> Result<Drawn, PlotError> {
    super::picture(path, (1100, 700), |root, drawn| draw(root, drawn, b))
}

fn draw(root: &layout::Area<'_>, drawn: &mut Drawn, b: &Bars<'_>) -> Result<(), String> {
    let has_font = drawn.has_font;
    let top = if has_font {
        layout::title(root, drawn, b.title)?
    } else {
        10
    };
    let entries: Vec<(Option<RGBColor>, String)> = b
        .series
        .iter()
        .enumerate()
        .map(|(i, (label, _))| (Some(COLOURS[i % COLOURS.len()]), label.clone()))
        .collect();
    let body = layout::top_legend(root, drawn, top, &entries)?;
    let values: Vec<f64> = b
        .series
        .iter()
        .flat_map(|(_, v)| v.iter().copied())
        .filter(|v| v.is_finite() && *v > 0.0)
        .collect();
    let lo = values.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = values.iter().copied().fold(0.0, f64::max);
    // Room below the smallest bar and beyond the largest, for its value.
    let (x0, x1) = if values.is_empty() {
        (1.0, 10.0)
    } else {
        (lo / 3.0, hi * 4.0)
    };
    let ticks = log_ticks(x0, x1);
    let n = b.cases.len().max(1) as f64;
    let mut builder = ChartBuilder::on(&body);
    builder.margin(16);
    // The cases' names stand left of their groups.
    let name_w = if has_font {
        b.cases
            .iter()
            .map(|c| layout::measure(root, c, 14).0)
            .max()
            .unwrap_or(0)
            .clamp(60, 360)
            + 16
    } else {
        0
    };
    if has_font {
        builder.x_label_area_size(50).y_label_area_size(name_w);
    }
    let mut chart = builder
        .build_cartesian_2d(super::ticks::logarithmic(x0..x1, ticks), 0.0..n)
        .map_err(|e| e.to_string())?;
    let xt = std::cell::RefCell::new(Vec::new());
    let fx = |v: &f64| {
        xt.borrow_mut().push(tick_label(*v));
        tick_label(*v)
    };
    let mut mesh = chart.configure_mesh();
    mesh.disable_y_mesh().y_labels(0);
    if has_font {
        mesh.x_desc(b.value_label)
            .x_label_formatter(&fx)
            .axis_desc_style(("sans-serif", 15))
            .label_style(("sans-serif", 14));
    } else {
        mesh.disable_x_mesh().x_labels(0);
    }
    mesh.draw().map_err(|e| e.to_string())?;
    drawn.x_ticks = xt.borrow().clone();
    let k = b.series.len().max(1) as f64;
    let band = 0.8 / k;
    for (ci, case) in b.cases.iter().enumerate() {
        // Case 0 at the top.
        let y_top = n - ci as f64 - 0.1;
        for (si, (_, v)) in b.series.iter().enumerate() {
            let value = v.get(ci).copied().unwrap_or(f64::NAN);
            if !(value.is_finite() && value > 0.0) {
                continue;
            }
            let (ya, yb) = (y_top - (si as f64 + 1.0) * band, y_top - si as f64 * band);
            let c = COLOURS[si % COLOURS.len()];
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [(x0, ya + 0.1 * band), (value, yb - 0.1 * band)],
                    c.filled(),
                )))
                .map_err(|e| e.to_string())?;
            if has_font {
                let (px, py) = chart.backend_coord(&(value, yb - 0.1 * band));
                let label = tick_label(value);
                layout::text(root, drawn, &label, (px + 4, py), 12, BLACK)?;
            }
        }
        if has_font {
            let (_, py) = chart.backend_coord(&(x0, n - ci as f64 - 0.5));
            let (px, _) = chart.backend_coord(&(x0, 0.0));
            let (w, h) = layout::measure(root, case, 14);
            layout::text(
                root,
                drawn,
                case,
                (px - w as i32 - 8, py - h as i32 / 2),
                14,
                BLACK,
            )?;
        }
    }
    Ok(())
}
