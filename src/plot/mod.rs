//! Error-against-time scatter plots (plotters, PNG), e.g. `nerfpp bench --knobs`' knob table.
//!
//! Text needs a TrueType font: the first of [`FONT_PATHS`] (or the one given to [`init_font`])
//! that exists is registered with plotters; without one the plot is drawn without text and the caller is
//! told so.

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

/// One point: a label, run time (x) and error measure (y).
#[derive(Clone, Debug)]
pub struct Point {
    pub label: String,
    pub seconds: f64,
    pub value: f64,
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

/// The axes of [`scatter_png`]: each point's x (seconds, at least 1e-6), the x range (log
/// scale, a factor 1.5 of margin) and the y range of the finite values with its padding.
struct ScatterAxes {
    xs: Vec<f64>,
    x: (f64, f64),
    y: (f64, f64),
    pad: f64,
}

fn scatter_axes(points: &[Point]) -> ScatterAxes {
    let finite: Vec<f64> = points
        .iter()
        .map(|p| p.value)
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
    let (y0, y1) = (lo - pad, hi + pad);
    let xs: Vec<f64> = points.iter().map(|p| p.seconds.max(1e-6)).collect();
    let (x0, x1) = xs
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    let (x0, x1) = if x0.is_finite() {
        (x0 / 1.5, x1 * 1.5)
    } else {
        (1e-3, 1.0)
    };
    ScatterAxes {
        xs,
        x: (x0, x1),
        y: (y0, y1),
        pad,
    }
}

/// Draws `points` as a labelled scatter plot (x: seconds, log scale; y: `y_label`) into the
/// PNG `path`, written atomically, with their Pareto front ([`pareto_front`]) as a line and
/// point `chosen` (if any) in red. Returns whether text could be drawn (a font was found).
/// Non-finite values are drawn at the top edge and labelled as such.
pub fn scatter_png(
    path: &Path,
    title: &str,
    y_label: &str,
    points: &[Point],
    chosen: Option<usize>,
) -> Result<bool, PlotError> {
    let err = draw_error(path);
    let has_font = font();
    let ScatterAxes {
        xs,
        x: (x0, x1),
        y: (y0, y1),
        pad,
    } = scatter_axes(points);
    let (w, h) = (1100u32, 700u32);
    let mut rgb = vec![0u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
        // Points are numbered; the legend on the right names them (labels of nearby points
        // would overlap on the chart).
        let (plot_area, legend) = root.split_horizontally(w - 330);
        if has_font {
            for (i, p) in points.iter().enumerate() {
                let line = format!(
                    "{:>2}{} {}",
                    i + 1,
                    if chosen == Some(i) { "*" } else { " " },
                    p.label
                );
                legend
                    .draw(&Text::new(
                        line,
                        (5, 60 + 20 * i as i32),
                        ("sans-serif", 14).into_font(),
                    ))
                    .map_err(|e| err(e.to_string()))?;
            }
        }
        let mut builder = ChartBuilder::on(&plot_area);
        builder.margin(20);
        if has_font {
            builder
                .caption(title, ("sans-serif", 22))
                .x_label_area_size(45)
                .y_label_area_size(60);
        }
        let mut chart = builder
            .build_cartesian_2d((x0..x1).log_scale(), y0..y1)
            .map_err(|e| err(e.to_string()))?;
        let mut mesh = chart.configure_mesh();
        if has_font {
            mesh.x_desc("seconds (log scale)")
                .y_desc(y_label)
                .x_label_formatter(&|v| format!("{v:.3}"));
        } else {
            mesh.disable_x_mesh().disable_y_mesh();
        }
        mesh.draw().map_err(|e| err(e.to_string()))?;
        let y_of = |p: &Point| {
            if p.value.is_finite() {
                p.value
            } else {
                y1 - pad * 0.3
            }
        };
        let front: Vec<(f64, f64)> = pareto_front(points)
            .into_iter()
            .map(|i| (xs[i], y_of(&points[i])))
            .collect();
        if front.len() > 1 {
            chart
                .draw_series(LineSeries::new(
                    front,
                    RGBColor(120, 120, 120).stroke_width(2),
                ))
                .map_err(|e| err(e.to_string()))?;
        }
        for (i, (p, &x)) in points.iter().zip(&xs).enumerate() {
            let (y, label) = if p.value.is_finite() {
                (p.value, format!("{}", i + 1))
            } else {
                (y_of(p), format!("{} ({})", i + 1, p.value))
            };
            let colour = if chosen == Some(i) { RED } else { BLUE };
            let marker = EmptyElement::at((x, y))
                + Circle::new(
                    (0, 0),
                    if chosen == Some(i) { 8 } else { 5 },
                    colour.filled(),
                );
            if has_font {
                let text = Text::new(label, (7, -16), ("sans-serif", 14).into_font());
                chart
                    .draw_series(std::iter::once(marker + text))
                    .map_err(|e| err(e.to_string()))?;
            } else {
                chart
                    .draw_series(std::iter::once(marker))
                    .map_err(|e| err(e.to_string()))?;
            }
        }
        root.present().map_err(|e| err(e.to_string()))?;
    }
    write_png(path, w, h, rgb)?;
    Ok(has_font)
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

/// One curve of [`curves_png`]: a label and its (x, y) points in order.
#[derive(Clone, Debug)]
pub struct Series {
    pub label: String,
    pub points: Vec<(f64, f64)>,
}

/// Draws `series` as lines with point markers (x: `x_label`, linear; y: `y_label`) into the
/// PNG `path`, written atomically; non-finite points are left out. `secondary` (label, curve)
/// is drawn on a logarithmic right axis (a training run's learning rate against its PSNR).
/// Returns whether text could be drawn (a font was found).
pub fn curves_png(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series],
    secondary: Option<&Series>,
) -> Result<bool, PlotError> {
    let err = draw_error(path);
    let has_font = font();
    let (x0, x1, y0, y1) = curve_ranges(series);
    let (w, h) = (1000u32, 600u32);
    let mut rgb = vec![0u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
        let mut builder = ChartBuilder::on(&root);
        builder.margin(20);
        if has_font {
            builder
                .caption(title, ("sans-serif", 22))
                .x_label_area_size(45)
                .y_label_area_size(60);
            if secondary.is_some() {
                builder.right_y_label_area_size(70);
            }
        }
        let (sec, (s0, s1)) = secondary_points(secondary);
        let mut chart = builder
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(|e| err(e.to_string()))?
            .set_secondary_coord(x0..x1, (s0..s1).log_scale());
        let mut mesh = chart.configure_mesh();
        if has_font {
            mesh.x_desc(x_label).y_desc(y_label);
        } else {
            mesh.disable_x_mesh().disable_y_mesh();
        }
        mesh.draw().map_err(|e| err(e.to_string()))?;
        let colours = [BLUE, RED, GREEN, MAGENTA, CYAN, BLACK];
        for (i, s) in series.iter().enumerate() {
            let c = colours[i % colours.len()];
            let p: Vec<(f64, f64)> = s
                .points
                .iter()
                .copied()
                .filter(|(x, y)| x.is_finite() && y.is_finite())
                .collect();
            let line = chart
                .draw_series(LineSeries::new(p.iter().copied(), c.stroke_width(2)))
                .map_err(|e| err(e.to_string()))?;
            if has_font {
                let label = s.label.clone();
                line.label(label).legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2))
                });
            }
            if p.len() <= 200 {
                chart
                    .draw_series(p.iter().map(|&q| Circle::new(q, 3, c.filled())))
                    .map_err(|e| err(e.to_string()))?;
            }
        }
        if let Some(s) = secondary {
            if has_font {
                chart
                    .configure_secondary_axes()
                    .y_desc(s.label.as_str())
                    .y_label_formatter(&|v| format!("{v:.0e}"))
                    .draw()
                    .map_err(|e| err(e.to_string()))?;
            }
            let c = BLACK.mix(0.6);
            let line = chart
                .draw_secondary_series(LineSeries::new(sec.iter().copied(), c.stroke_width(1)))
                .map_err(|e| err(e.to_string()))?;
            if has_font {
                line.label(s.label.clone()).legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(1))
                });
            }
        }
        if has_font {
            chart
                .configure_series_labels()
                // Rising curves leave the lower right empty (the default, middle right, hid
                // the end of a training curve).
                .position(SeriesLabelPosition::LowerRight)
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .draw()
                .map_err(|e| err(e.to_string()))?;
        }
        root.present().map_err(|e| err(e.to_string()))?;
    }
    write_png(path, w, h, rgb)?;
    Ok(has_font)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_front_keeps_what_nothing_beats_in_time_and_value() {
        let p = |seconds: f64, value: f64| Point {
            label: String::new(),
            seconds,
            value,
        };
        // exact (slow, best), a fast good set, a slower worse one, the fastest worst one.
        let pts = [
            p(4.0, f64::INFINITY),
            p(2.0, 50.0),
            p(3.0, 48.0),
            p(1.0, 40.0),
        ];
        assert_eq!(pareto_front(&pts), vec![3, 1, 0]);
        assert_eq!(
            pareto_front(&[p(1.0, 1.0), p(1.0, 1.0)]),
            vec![0, 1],
            "ties beat neither"
        );
    }
}
