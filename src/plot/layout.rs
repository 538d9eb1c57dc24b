//! Text that is measured before it is drawn: titles that shrink or wrap to the picture's
//! width, legends sized to their longest line, and the record of every text drawn and every
//! tick label ([`Drawn`]) that a test checks against the picture's edges.

use plotters::coord::ranged1d::Ranged;
use plotters::coord::Shift;
use plotters::prelude::*;

/// A drawn text and its box in the picture's pixels (top-left corner, size).
#[derive(Clone, Debug, PartialEq)]
pub struct TextBox {
    pub text: String,
    pub x: i32,
    pub y: i32,
    pub w: u32,
    pub h: u32,
}

/// What a picture holds besides its pixels: its size, whether it has text (a font was found),
/// every text drawn with its box, and the tick labels of each axis as drawn.
#[derive(Clone, Debug, Default)]
pub struct Drawn {
    pub width: u32,
    pub height: u32,
    pub has_font: bool,
    pub texts: Vec<TextBox>,
    pub x_ticks: Vec<String>,
    pub y_ticks: Vec<String>,
    /// A second y axis' tick labels (a training run's learning rate), where there is one.
    pub y2_ticks: Vec<String>,
}

impl Drawn {
    /// The texts whose box runs past the picture's edge.
    pub fn overflowing(&self) -> Vec<&TextBox> {
        self.texts
            .iter()
            .filter(|t| {
                t.x < 0
                    || t.y < 0
                    || t.x as i64 + t.w as i64 > self.width as i64
                    || t.y as i64 + t.h as i64 > self.height as i64
            })
            .collect()
    }
}

pub(crate) type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;

pub(crate) fn font_of(size: u32) -> TextStyle<'static> {
    TextStyle::from(("sans-serif", size).into_font())
}

/// `text`'s size in pixels at `size` points (0 where it cannot be measured).
pub(crate) fn measure(area: &Area<'_>, text: &str, size: u32) -> (u32, u32) {
    area.estimate_text_size(text, &font_of(size))
        .unwrap_or((0, 0))
}

/// Draws `text` at `(x, y)` of `area` (its top-left corner) and records its box.
pub(crate) fn text(
    area: &Area<'_>,
    drawn: &mut Drawn,
    s: &str,
    (x, y): (i32, i32),
    size: u32,
    colour: RGBColor,
) -> Result<(), String> {
    let (w, h) = measure(area, s, size);
    let (bx, by) = area.get_base_pixel();
    area.draw(&Text::new(
        s.to_string(),
        (x, y),
        font_of(size).color(&colour),
    ))
    .map_err(|e| e.to_string())?;
    drawn.texts.push(TextBox {
        text: s.to_string(),
        x: bx + x,
        y: by + y,
        w,
        h,
    });
    Ok(())
}

/// `s` cut at spaces into lines no wider than `max_w` pixels at `size` (a word wider than that
/// gets a line of its own).
pub(crate) fn wrap(area: &Area<'_>, s: &str, size: u32, max_w: u32) -> Vec<String> {
    let mut lines: Vec<String> = Vec::new();
    let mut cur = String::new();
    for word in s.split(' ') {
        let next = if cur.is_empty() {
            word.to_string()
        } else {
            format!("{cur} {word}")
        };
        if !cur.is_empty() && measure(area, &next, size).0 > max_w {
            lines.push(std::mem::take(&mut cur));
            cur = word.to_string();
        } else {
            cur = next;
        }
    }
    if !cur.is_empty() {
        lines.push(cur);
    }
    lines
}

/// `s` on one line of at most `max_w` pixels: at the largest size of `sizes` (descending) where
/// it fits, else at the smallest, cut short with an ellipsis.
pub(crate) fn fit_line(area: &Area<'_>, s: &str, max_w: u32, sizes: &[u32]) -> (String, u32) {
    for &z in sizes {
        if measure(area, s, z).0 <= max_w {
            return (s.to_string(), z);
        }
    }
    let z = *sizes.last().unwrap_or(&10);
    let mut t: Vec<char> = s.chars().collect();
    while !t.is_empty() {
        t.pop();
        let cut: String = t.iter().collect::<String>() + "…";
        if measure(area, &cut, z).0 <= max_w {
            return (cut, z);
        }
    }
    (String::new(), z)
}

/// The title across the top of `root`: at 20 points where it fits the width, smaller down to
/// 14, else wrapped at 14. Returns the height it takes.
pub(crate) fn title(root: &Area<'_>, drawn: &mut Drawn, s: &str) -> Result<u32, String> {
    let max_w = root.dim_in_pixel().0.saturating_sub(24);
    let size = (14..=20)
        .rev()
        .find(|z| measure(root, s, *z).0 <= max_w)
        .unwrap_or(14);
    let lines = wrap(root, s, size, max_w);
    let line_h = size + 6;
    for (i, l) in lines.iter().enumerate() {
        text(
            root,
            drawn,
            l,
            (12, 8 + (i as u32 * line_h) as i32),
            size,
            BLACK,
        )?;
    }
    Ok(12 + lines.len() as u32 * line_h)
}

/// A legend: `entries` (a colour swatch, where given, and a text) from `(x, y)` of `area`, each
/// wrapped to `max_w`, at the largest size of 14 down to 10 at which they fit `max_h`.
pub(crate) fn legend(
    area: &Area<'_>,
    drawn: &mut Drawn,
    entries: &[(Option<RGBColor>, String)],
    (x, y): (i32, i32),
    (max_w, max_h): (u32, u32),
) -> Result<(), String> {
    let layout = |size: u32| -> Vec<(Option<RGBColor>, Vec<String>)> {
        entries
            .iter()
            .map(|(c, s)| (*c, wrap(area, s, size, max_w.saturating_sub(22))))
            .collect()
    };
    let height = |l: &[(Option<RGBColor>, Vec<String>)], size: u32| -> u32 {
        l.iter().map(|(_, v)| v.len() as u32).sum::<u32>() * (size + 5)
    };
    let size = (10..=14)
        .rev()
        .find(|z| height(&layout(*z), *z) <= max_h)
        .unwrap_or(10);
    let mut row = y;
    for (colour, lines) in layout(size) {
        if let Some(c) = colour {
            area.draw(&Rectangle::new(
                [(x, row + 3), (x + 14, row + 3 + size as i32 - 4)],
                c.filled(),
            ))
            .map_err(|e| e.to_string())?;
        }
        for l in lines {
            text(area, drawn, &l, (x + 22, row), size, BLACK)?;
            row += size as i32 + 5;
        }
    }
    Ok(())
}

/// A legend of `entries` across the picture under its title (at `top`), one line each where
/// there is a font; returns the area below it.
pub(crate) fn top_legend<'a>(
    root: &Area<'a>,
    drawn: &mut Drawn,
    top: u32,
    entries: &[(Option<RGBColor>, String)],
) -> Result<Area<'a>, String> {
    let legend_h = if drawn.has_font {
        22 * entries.len() as u32 + 6
    } else {
        0
    };
    let (head, body) = root.split_vertically(top + legend_h);
    if drawn.has_font {
        let (w, _) = root.dim_in_pixel();
        legend(&head, drawn, entries, (60, top as i32), (w - 80, legend_h))?;
    }
    Ok(body)
}

/// Splits `body` (below the title at `top`) into the plot area and a legend panel on the right
/// as wide as its widest entry (240 pixels to two fifths of the picture), draws `entries` there
/// where there is a font, and returns the plot area.
pub(crate) fn side_legend<'a>(
    root: &Area<'a>,
    body: &Area<'a>,
    drawn: &mut Drawn,
    entries: &[(Option<RGBColor>, String)],
    top: u32,
) -> Result<Area<'a>, String> {
    let (w, h) = root.dim_in_pixel();
    let widest = entries
        .iter()
        .map(|(_, t)| measure(root, t, 14).0 + 30)
        .max()
        .unwrap_or(0);
    let legend_w = widest.clamp(240, w * 2 / 5);
    let (plot_area, panel) = body.split_horizontally(w - legend_w);
    if drawn.has_font {
        legend(
            &panel,
            drawn,
            entries,
            (4, 24),
            (legend_w - 12, h - top - 34),
        )?;
    }
    Ok(plot_area)
}

/// Draws `chart`'s mesh numbered at its axes' ticks (labels by `fmt`, axis names `desc`; no
/// text or grid without a font) and returns the x and y tick labels as drawn.
pub(crate) fn numbered_mesh<X, Y>(
    chart: &mut ChartContext<'_, BitMapBackend<'_>, Cartesian2d<X, Y>>,
    has_font: bool,
    (x_desc, y_desc): (&str, &str),
    fmt: fn(f64) -> String,
) -> Result<(Vec<String>, Vec<String>), String>
where
    X: Ranged<ValueType = f64> + plotters::coord::ranged1d::ValueFormatter<f64>,
    Y: Ranged<ValueType = f64> + plotters::coord::ranged1d::ValueFormatter<f64>,
{
    let (xt, yt) = (
        std::cell::RefCell::new(Vec::new()),
        std::cell::RefCell::new(Vec::new()),
    );
    let fx = |v: &f64| {
        xt.borrow_mut().push(fmt(*v));
        fmt(*v)
    };
    let fy = |v: &f64| {
        yt.borrow_mut().push(fmt(*v));
        fmt(*v)
    };
    let mut mesh = chart.configure_mesh();
    if has_font {
        mesh.x_desc(x_desc)
            .y_desc(y_desc)
            .x_label_formatter(&fx)
            .y_label_formatter(&fy)
            .axis_desc_style(("sans-serif", 15))
            .label_style(("sans-serif", 14));
    } else {
        mesh.disable_x_mesh().disable_y_mesh();
    }
    mesh.draw().map_err(|e| e.to_string())?;
    let ticks = (xt.borrow().clone(), yt.borrow().clone());
    Ok(ticks)
}
