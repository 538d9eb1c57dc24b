//! A capture's cameras seen from above (x against z) and from the side (x against y), in the
//! normalised scene's units, inside the unit sphere the foreground network covers: each camera
//! a dot in its split's colour with a short line along its viewing direction.

use std::path::Path;

use plotters::prelude::*;

use super::layout::{self, Drawn};
use super::ticks::{linear_ticks, tick_label};
use super::PlotError;

/// One camera: its split ("train", "test", a path), centre and viewing direction (world).
#[derive(Clone, Debug)]
pub struct CameraMark {
    pub split: String,
    pub centre: [f64; 3],
    pub forward: [f64; 3],
}

fn colour_of(split: &str) -> RGBColor {
    match split {
        "train" => RGBColor(25, 75, 230),
        "test" => RGBColor(230, 50, 25),
        _ => RGBColor(25, 170, 50),
    }
}

/// Draws `cameras` into the PNG `path`, written atomically, titled `title`; the axes span the
/// unit sphere or the farthest camera, whichever is larger. Returns what was drawn.
pub fn cameras_png(path: &Path, title: &str, cameras: &[CameraMark]) -> Result<Drawn, PlotError> {
    super::picture(path, (1100, 560), |root, drawn| {
        draw(root, drawn, title, cameras)
    })
}

fn draw(
    root: &layout::Area<'_>,
    drawn: &mut Drawn,
    title: &str,
    cameras: &[CameraMark],
) -> Result<(), String> {
    let has_font = drawn.has_font;
    let top = if has_font {
        layout::title(root, drawn, title)?
    } else {
        10
    };
    let mut splits: Vec<(String, usize)> = Vec::new();
    for c in cameras {
        match splits.iter_mut().find(|(s, _)| *s == c.split) {
            Some(e) => e.1 += 1,
            None => splits.push((c.split.clone(), 1)),
        }
    }
    let mut entries: Vec<(Option<RGBColor>, String)> = splits
        .iter()
        .map(|(s, n)| (Some(colour_of(s)), format!("{s}: {n} cameras")))
        .collect();
    entries.push((
        Some(RGBColor(150, 150, 150)),
        "the unit sphere (foreground)".into(),
    ));
    entries.push((None, "lines: viewing directions".into()));
    let (_, body) = root.split_vertically(top);
    let panels = layout::side_legend(root, &body, drawn, &entries, top)?;
    let extent = cameras
        .iter()
        .map(|c| c.centre.iter().fold(0.0f64, |m, v| m.max(v.abs())))
        .fold(1.0f64, f64::max)
        * 1.1;
    let ticks = linear_ticks(-extent, extent, 4);
    let halves = panels.split_evenly((1, 2));
    let views = [
        ("seen from above", (0usize, 2usize), ("x", "z")),
        ("seen from the side", (0, 1), ("x", "y")),
    ];
    for (area, (name, (a, b), (xa, ya))) in halves.iter().zip(views) {
        let mut builder = ChartBuilder::on(area);
        builder.margin(14);
        if has_font {
            builder
                .caption(name, ("sans-serif", 16))
                .x_label_area_size(46)
                .y_label_area_size(56);
        }
        let mut chart = builder
            .build_cartesian_2d(
                super::ticks::linear(-extent..extent, ticks.clone()),
                super::ticks::linear(-extent..extent, ticks.clone()),
            )
            .map_err(|e| e.to_string())?;
        let (x_desc, y_desc) = (format!("{xa} (scene units)"), format!("{ya} (scene units)"));
        let (xt, yt) = layout::numbered_mesh(&mut chart, has_font, (&x_desc, &y_desc), tick_label)?;
        drawn.x_ticks.extend(xt);
        drawn.y_ticks.extend(yt);
        let circle = (0..=360).map(|i| {
            let t = i as f64 / 360.0 * std::f64::consts::TAU;
            (t.cos(), t.sin())
        });
        chart
            .draw_series(LineSeries::new(circle, RGBColor(150, 150, 150)))
            .map_err(|e| e.to_string())?;
        let reach = extent * 0.12;
        for c in cameras {
            let (p, d) = ((c.centre[a], c.centre[b]), (c.forward[a], c.forward[b]));
            chart
                .draw_series(std::iter::once(PathElement::new(
                    vec![p, (p.0 + reach * d.0, p.1 + reach * d.1)],
                    RGBColor(90, 90, 90),
                )))
                .map_err(|e| e.to_string())?;
            chart
                .draw_series(std::iter::once(Circle::new(
                    p,
                    3,
                    colour_of(&c.split).filled(),
                )))
                .map_err(|e| e.to_string())?;
        }
    }
    Ok(())
}
