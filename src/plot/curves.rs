//! Curves against a linear x axis (a training run's test and training PSNR against wall-clock
//! seconds), with an optional second curve on a logarithmic right axis (its learning rate);
//! both y axes numbered, the legend drawn below the title where the curves leave it room.

use std::path::Path;

use plotters::prelude::*;

use super::layout::{self, Drawn};
use super::ticks::{linear_ticks, log_ticks, sci_label, tick_label};
use super::PlotError;

/// One curve: a label and its (x, y) points in order.
#[derive(Clone, Debug)]
pub struct Series {
    pub label: String,
    pub points: Vec<(f64, f64)>,
}

/// The axes of [`curves_png`]: the finite points' x and y ranges, x from 0 at most, padded.
fn curve_ranges(series: &[Series]) -> (f64, f64, f64, f64) {
    let pts: Vec<(f64, f64)> = series
        .iter()
        .flat_map(|s| s.points.iter().copied())
        .filter(|(x, y)| x.is_finite() && y.is_finite())
        .collect();
    let fold = |f: fn(&(f64, f64)) -> f64| {
        pts.iter()
            .map(f)
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
                (a.min(v), b.max(v))
            })
    };
    let (mut x0, mut x1) = fold(|p| p.0);
    let (mut y0, mut y1) = fold(|p| p.1);
    if !x0.is_finite() {
        (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
    }
    let (xpad, ypad) = (((x1 - x0) * 0.03).max(1e-3), ((y1 - y0) * 0.1).max(0.5));
    let (x0, x1, y0, y1) = (x0.min(0.0), x1 + xpad, y0 - ypad, y1 + ypad);
    (x0, x1, y0, y1)
}

/// The secondary curve's positive finite points and its log axis' range.
fn secondary_points(secondary: Option<&Series>) -> (Vec<(f64, f64)>, (f64, f64)) {
    let sec: Vec<(f64, f64)> = secondary
        .map(|s| {
            s.points
                .iter()
                .copied()
                .filter(|(x, y)| x.is_finite() && y.is_finite() && *y > 0.0)
                .collect()
        })
        .unwrap_or_default();
    let (s0, s1) = sec.iter().fold((f64::INFINITY, 0.0f64), |(a, b), p| {
        (a.min(p.1), b.max(p.1))
    });
    let (s0, s1) = if s0.is_finite() {
        (s0 / 1.5, s1 * 1.5)
    } else {
        (1e-4, 1e-2)
    };
    (sec, (s0, s1))
}

const COLOURS: [RGBColor; 6] = [BLUE, RED, GREEN, MAGENTA, CYAN, BLACK];
const GREY: RGBColor = RGBColor(100, 100, 100);

/// Draws `series` as lines with point markers (x: `x_label`, linear; y: `y_label`) into the
/// PNG `path`, written atomically; non-finite points are left out. `secondary` is drawn on a
/// logarithmic right axis. Returns what was drawn (text, tick labels of the three axes).
pub fn curves_png(
    path: &Path,
    title: &str,
    (x_label, y_label): (&str, &str),
    series: &[Series],
    secondary: Option<&Series>,
) -> Result<Drawn, PlotError> {
    super::picture(path, (1000, 600), |root, drawn| {
        draw(root, drawn, title, (x_label, y_label), series, secondary)
    })
}

fn draw(
    root: &layout::Area<'_>,
    drawn: &mut Drawn,
    title: &str,
    (x_label, y_label): (&str, &str),
    series: &[Series],
    secondary: Option<&Series>,
) -> Result<(), String> {
    let has_font = drawn.has_font;
    let top = if has_font {
        layout::title(root, drawn, title)?
    } else {
        10
    };
    // The legend: one line under the title, swatches in the curves' colours.
    let mut entries: Vec<(Option<RGBColor>, String)> = series
        .iter()
        .enumerate()
        .map(|(i, s)| (Some(COLOURS[i % COLOURS.len()]), s.label.clone()))
        .collect();
    if let Some(s) = secondary {
        entries.push((Some(GREY), format!("{} (right axis, log scale)", s.label)));
    }
    let body = layout::top_legend(root, drawn, top, &entries)?;
    let (x0, x1, y0, y1) = curve_ranges(series);
    let (sec, (s0, s1)) = secondary_points(secondary);
    let (x_ticks, y_ticks, st_v) = (
        linear_ticks(x0, x1, 8),
        linear_ticks(y0, y1, 6),
        log_ticks(s0, s1),
    );
    let mut builder = ChartBuilder::on(&body);
    builder.margin(16);
    if has_font {
        builder.x_label_area_size(50).y_label_area_size(70);
        if secondary.is_some() {
            builder.right_y_label_area_size(80);
        }
    }
    let mut chart = builder
        .build_cartesian_2d(
            super::ticks::linear(x0..x1, x_ticks),
            super::ticks::linear(y0..y1, y_ticks),
        )
        .map_err(|e| e.to_string())?
        .set_secondary_coord(x0..x1, super::ticks::logarithmic(s0..s1, st_v.clone()));
    (drawn.x_ticks, drawn.y_ticks) =
        layout::numbered_mesh(&mut chart, has_font, (x_label, y_label), tick_label)?;
    let st = std::cell::RefCell::new(Vec::new());
    let fs = |v: &f64| {
        st.borrow_mut().push(sci_label(*v));
        sci_label(*v)
    };
    for (i, s) in series.iter().enumerate() {
        let c = COLOURS[i % COLOURS.len()];
        let p: Vec<(f64, f64)> = s
            .points
            .iter()
            .copied()
            .filter(|(x, y)| x.is_finite() && y.is_finite())
            .collect();
        chart
            .draw_series(LineSeries::new(p.iter().copied(), c.stroke_width(2)))
            .map_err(|e| e.to_string())?;
        if p.len() <= 200 {
            chart
                .draw_series(p.iter().map(|&q| Circle::new(q, 3, c.filled())))
                .map_err(|e| e.to_string())?;
        }
    }
    if let Some(s) = secondary {
        if has_font {
            chart
                .configure_secondary_axes()
                .y_desc(s.label.as_str())
                .y_labels(st_v.len().max(1))
                .y_label_formatter(&fs)
                .axis_desc_style(("sans-serif", 15))
                .label_style(("sans-serif", 14))
                .draw()
                .map_err(|e| e.to_string())?;
        }
        chart
            .draw_secondary_series(LineSeries::new(sec.iter().copied(), GREY.stroke_width(1)))
            .map_err(|e| e.to_string())?;
    }
    drawn.y2_ticks = st.borrow().clone();
    Ok(())
}
