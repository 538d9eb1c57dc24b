//! Error against run time, one point per setting (the probe's knob sets, `bench --knobs`' knob
//! table): seconds on a numbered log axis, the error measure on a linear one, the Pareto front,
//! the point the job took in red, the budget drawn and explained, a legend that names the points.

use std::path::Path;

use plotters::prelude::*;

use super::layout::{self, Drawn};
use super::ticks::{linear_ticks, log_ticks, tick_label};
use super::PlotError;

/// One point: a label, run time (x) and error measure (y), and whether it holds the budget
/// (`None`: no budget applies, as to the exact render itself).
#[derive(Clone, Debug)]
pub struct Point {
    pub label: String,
    pub seconds: f64,
    pub value: f64,
    pub within_budget: Option<bool>,
}

/// A scatter plot's content: its title, the axes' names with units, the points, the point the
/// job took and why, and the budget (a line where the y axis is what it bounds; else hollow
/// markers for the points outside it, explained).
#[derive(Clone, Debug)]
pub struct Scatter<'a> {
    pub title: &'a str,
    pub x_label: &'a str,
    pub y_label: &'a str,
    pub points: &'a [Point],
    pub chosen: Option<(usize, &'a str)>,
    pub budget_line: Option<Budget<'a>>,
    pub outside_budget: Option<&'a str>,
}

/// A budget drawn as a horizontal line: its value on the y axis, a short label beside the
/// line ("budget 45 dB") and what it means (in the legend).
#[derive(Clone, Copy, Debug)]
pub struct Budget<'a> {
    pub value: f64,
    pub label: &'a str,
    pub meaning: &'a str,
}

/// The points no other point beats in both time and value (less or equal time and a higher
/// or equal value, one of them strictly): their indices, fastest first. A non-finite value
/// counts as the highest.
pub fn pareto_front(points: &[Point]) -> Vec<usize> {
    let v = |p: &Point| {
        if p.value.is_nan() {
            f64::NEG_INFINITY
        } else {
            p.value
        }
    };
    let mut front: Vec<usize> = (0..points.len())
        .filter(|&i| {
            !points.iter().enumerate().any(|(j, q)| {
                j != i
                    && q.seconds <= points[i].seconds
                    && v(q) >= v(&points[i])
                    && (q.seconds < points[i].seconds || v(q) > v(&points[i]))
            })
        })
        .collect();
    front.sort_by(|&a, &b| points[a].seconds.total_cmp(&points[b].seconds));
    front
}

/// The axes: each point's x (seconds, at least 1e-6), the x range (log scale, a factor 1.5 of
/// margin), the y range of the finite values and the budget line with its padding.
struct Axes {
    xs: Vec<f64>,
    x: (f64, f64),
    y: (f64, f64),
    pad: f64,
}

fn axes(s: &Scatter<'_>) -> Axes {
    let finite: Vec<f64> = s
        .points
        .iter()
        .map(|p| p.value)
        .chain(s.budget_line.map(|b| b.value))
        .filter(|v| v.is_finite())
        .collect();
    let (mut lo, mut hi) = finite
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    if !lo.is_finite() {
        (lo, hi) = (0.0, 1.0);
    }
    let pad = ((hi - lo) * 0.15).max(0.5);
    let xs: Vec<f64> = s.points.iter().map(|p| p.seconds.max(1e-6)).collect();
    let (x0, x1) = xs
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    let x = if x0.is_finite() {
        (x0 / 1.5, x1 * 1.5)
    } else {
        (1e-3, 1.0)
    };
    Axes {
        xs,
        x,
        y: (lo - pad, hi + pad),
        pad,
    }
}

/// The legend's lines: the points by number (the chosen one starred), then what the colours,
/// markers and lines mean.
fn legend_entries(s: &Scatter<'_>) -> Vec<(Option<RGBColor>, String)> {
    let chosen = s.chosen.map(|c| c.0);
    let mut e: Vec<(Option<RGBColor>, String)> = s
        .points
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let star = if chosen == Some(i) { "*" } else { "" };
            (None, format!("{}{star}  {}", i + 1, p.label))
        })
        .collect();
    e.push((None, String::new()));
    if let Some((_, why)) = s.chosen {
        e.push((Some(RED), format!("red, *: {why}")));
    }
    e.push((
        Some(RGBColor(120, 120, 120)),
        "grey line: the Pareto front (nothing is both faster and better)".into(),
    ));
    if let Some(b) = s.budget_line {
        e.push((
            Some(RGBColor(200, 120, 0)),
            format!("dashed line: {}, {}", b.label, b.meaning),
        ));
    }
    if let Some(what) = s.outside_budget {
        if s.points.iter().any(|p| p.within_budget == Some(false)) {
            e.push((None, format!("hollow: {what}")));
        }
    }
    if s.points.iter().any(|p| !p.value.is_finite()) {
        e.push((
            None,
            "at the top edge: no error (PSNR ∞) or none measured".into(),
        ));
    }
    e
}

/// Draws `s` into the PNG `path`, written atomically; returns what was drawn (whether there
/// is text: a font was found; every text's box; the tick labels).
pub fn scatter_png(path: &Path, s: &Scatter<'_>) -> Result<Drawn, PlotError> {
    super::picture(path, (1100, 700), |root, drawn| draw(root, s, drawn))
}

fn draw(root: &layout::Area<'_>, s: &Scatter<'_>, drawn: &mut Drawn) -> Result<(), String> {
    let has_font = drawn.has_font;
    let top = if has_font {
        layout::title(root, drawn, s.title)?
    } else {
        10
    };
    let (_, body) = root.split_vertically(top);
    let entries = legend_entries(s);
    let plot_area = layout::side_legend(root, &body, drawn, &entries, top)?;
    let Axes {
        xs,
        x: (x0, x1),
        y: (y0, y1),
        pad,
    } = axes(s);
    let x_ticks = log_ticks(x0, x1);
    let y_ticks = linear_ticks(y0, y1, 6);
    let mut builder = ChartBuilder::on(&plot_area);
    builder.margin(16);
    if has_font {
        builder.x_label_area_size(50).y_label_area_size(70);
    }
    let mut chart = builder
        .build_cartesian_2d(
            super::ticks::logarithmic(x0..x1, x_ticks.clone()),
            super::ticks::linear(y0..y1, y_ticks.clone()),
        )
        .map_err(|e| e.to_string())?;
    let x_desc = format!("{} (log scale)", s.x_label);
    (drawn.x_ticks, drawn.y_ticks) =
        layout::numbered_mesh(&mut chart, has_font, (&x_desc, s.y_label), tick_label)?;
    marks(root, &mut chart, drawn, s, &xs, (x0, x1, y1 - pad * 0.3))
}

/// The budget line, the Pareto front and the numbered points (non-finite values at `top`).
fn marks<X, Y>(
    root: &layout::Area<'_>,
    chart: &mut ChartContext<'_, BitMapBackend<'_>, Cartesian2d<X, Y>>,
    drawn: &mut Drawn,
    s: &Scatter<'_>,
    xs: &[f64],
    (x0, x1, top): (f64, f64, f64),
) -> Result<(), String>
where
    X: Ranged<ValueType = f64>,
    Y: Ranged<ValueType = f64>,
{
    let has_font = drawn.has_font;
    let y_of = |p: &Point| if p.value.is_finite() { p.value } else { top };
    if let Some(b) = s.budget_line {
        // Dashes of a fortieth of the axis each, in log steps.
        let orange = RGBColor(200, 120, 0);
        for k in (0..40).step_by(2) {
            let at = |k: i32| x0 * (x1 / x0).powf(k as f64 / 40.0);
            chart
                .draw_series(std::iter::once(PathElement::new(
                    vec![(at(k), b.value), (at(k + 1), b.value)],
                    orange.stroke_width(2),
                )))
                .map_err(|e| e.to_string())?;
        }
        if has_font {
            let (px, py) = chart.backend_coord(&(x1, b.value));
            let lw = layout::measure(root, b.label, 13).0 as i32;
            layout::text(root, drawn, b.label, (px - lw - 6, py - 18), 13, orange)?;
        }
    }
    let front: Vec<(f64, f64)> = pareto_front(s.points)
        .into_iter()
        .map(|i| (xs[i], y_of(&s.points[i])))
        .collect();
    if front.len() > 1 {
        chart
            .draw_series(LineSeries::new(
                front,
                RGBColor(120, 120, 120).stroke_width(2),
            ))
            .map_err(|e| e.to_string())?;
    }
    let chosen = s.chosen.map(|c| c.0);
    for (i, (p, &x)) in s.points.iter().zip(xs).enumerate() {
        let y = y_of(p);
        let colour = if chosen == Some(i) { RED } else { BLUE };
        let r = if chosen == Some(i) { 8 } else { 5 };
        let style = if p.within_budget == Some(false) {
            colour.stroke_width(2)
        } else {
            colour.filled()
        };
        chart
            .draw_series(std::iter::once(Circle::new((x, y), r, style)))
            .map_err(|e| e.to_string())?;
        if has_font {
            let label = if p.value.is_finite() {
                format!("{}", i + 1)
            } else {
                format!("{} (∞)", i + 1)
            };
            let (px, py) = chart.backend_coord(&(x, y));
            layout::text(root, drawn, &label, (px + 7, py - 20), 14, BLACK)?;
        }
    }
    Ok(())
}
