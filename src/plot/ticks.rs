//! Where an axis is numbered and how a number is written there. A log axis inside one decade
//! gets ticks too (plotters numbers only its powers of ten, so a range of 0.3 to 2 s had none).

/// Tick values in `[lo, hi]` on a logarithmic axis: the powers of ten where there are at least
/// three, else 1-2-5 steps, else 1, 1.5, 2, 3, … 9 steps, else (a range narrower than that)
/// evenly spaced ticks ([`linear_ticks`]). At most ten; none for an empty or non-positive range.
pub fn log_ticks(lo: f64, hi: f64) -> Vec<f64> {
    if !(lo > 0.0 && hi > lo && hi.is_finite()) {
        return Vec::new();
    }
    let mantissas: [&[f64]; 3] = [
        &[1.0],
        &[1.0, 2.0, 5.0],
        &[1.0, 1.5, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0],
    ];
    for m in mantissas {
        let t = decade_ticks(lo, hi, m);
        if t.len() >= 3 {
            return if t.len() <= 10 { t } else { Vec::new() };
        }
    }
    linear_ticks(lo, hi, 5)
}

/// `m · 10^k` for every mantissa `m` and decade `k` that lands in `[lo, hi]`, ascending.
fn decade_ticks(lo: f64, hi: f64, mantissas: &[f64]) -> Vec<f64> {
    let (k0, k1) = (lo.log10().floor() as i32 - 1, hi.log10().ceil() as i32 + 1);
    let mut t: Vec<f64> = (k0..=k1)
        .flat_map(|k| mantissas.iter().map(move |m| m * 10f64.powi(k)))
        .filter(|v| *v >= lo * (1.0 - 1e-9) && *v <= hi * (1.0 + 1e-9))
        .collect();
    t.sort_by(f64::total_cmp);
    t
}

/// About `n` evenly spaced ticks in `[lo, hi]` at a round step (1, 2 or 5 times a power of ten).
pub fn linear_ticks(lo: f64, hi: f64, n: usize) -> Vec<f64> {
    if !(hi > lo && lo.is_finite() && hi.is_finite()) || n == 0 {
        return Vec::new();
    }
    let raw = (hi - lo) / n as f64;
    let p = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * p)
        .find(|s| *s >= raw)
        .unwrap_or(10.0 * p);
    let first = (lo / step).ceil() as i64;
    let last = (hi / step).floor() as i64;
    (first..=last).map(|i| i as f64 * step).collect()
}

/// A tick's label: three significant digits at most, without trailing zeros (0.32, 1.5, 250).
pub fn tick_label(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return format!("{}", if v == 0.0 { 0.0 } else { v });
    }
    let decimals = (2 - v.abs().log10().floor() as i32).clamp(0, 8) as usize;
    let s = format!("{v:.decimals$}");
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}

/// A label in scientific notation for small or large values (5e-4, 1.5e-5), else [`tick_label`].
pub fn sci_label(v: f64) -> String {
    if v != 0.0 && (v.abs() < 0.01 || v.abs() >= 1e5) {
        let s = format!("{v:.1e}");
        s.replace(".0e", "e")
    } else {
        tick_label(v)
    }
}

/// An axis numbered at `ticks` (plotters' own key points otherwise: powers of ten on a log
/// axis), with no light mesh lines between them.
pub(crate) struct Ticked<R: plotters::coord::ranged1d::Ranged<ValueType = f64>> {
    pub inner: R,
    pub ticks: Vec<f64>,
}

impl<R: plotters::coord::ranged1d::Ranged<ValueType = f64>> plotters::coord::ranged1d::Ranged
    for Ticked<R>
{
    type ValueType = f64;
    type FormatOption = plotters::coord::ranged1d::DefaultFormatting;

    fn range(&self) -> std::ops::Range<f64> {
        self.inner.range()
    }

    fn map(&self, value: &f64, limit: (i32, i32)) -> i32 {
        self.inner.map(value, limit)
    }

    fn key_points<H: plotters::coord::ranged1d::KeyPointHint>(&self, hint: H) -> Vec<f64> {
        if hint.weight().allow_light_points() {
            Vec::new()
        } else {
            self.ticks.clone()
        }
    }

    fn axis_pixel_range(&self, limit: (i32, i32)) -> std::ops::Range<i32> {
        self.inner.axis_pixel_range(limit)
    }
}

/// A linear axis over `r` numbered at `ticks`.
pub(crate) fn linear(
    r: std::ops::Range<f64>,
    ticks: Vec<f64>,
) -> Ticked<plotters::coord::types::RangedCoordf64> {
    Ticked {
        inner: r.into(),
        ticks,
    }
}

/// A logarithmic axis over `r` numbered at `ticks`.
pub(crate) fn logarithmic(
    r: std::ops::Range<f64>,
    ticks: Vec<f64>,
) -> Ticked<plotters::coord::combinators::LogCoord<f64>> {
    use plotters::coord::combinators::IntoLogRange;
    Ticked {
        inner: r.log_scale().into(),
        ticks,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_log_axis_inside_a_decade_still_gets_ticks() {
        assert_eq!(log_ticks(0.05, 200.0), vec![0.1, 1.0, 10.0, 100.0]);
        assert_eq!(log_ticks(0.3, 2.5), vec![0.5, 1.0, 2.0]);
        let t = log_ticks(1.1, 1.9);
        assert!(t.len() >= 3, "{t:?}");
        assert!(t.iter().all(|v| (1.1..=1.9).contains(v)), "{t:?}");
        assert!(log_ticks(0.0, 1.0).is_empty());
    }

    #[test]
    fn labels_are_short_and_exact_enough() {
        let l: Vec<String> = [0.32, 1.5, 2.0, 250.0, 0.0123, 1e-4]
            .iter()
            .map(|v| tick_label(*v))
            .collect();
        assert_eq!(l, ["0.32", "1.5", "2", "250", "0.0123", "0.0001"]);
        assert_eq!(sci_label(5e-4), "5e-4");
        assert_eq!(sci_label(1.5e-5), "1.5e-5");
        assert_eq!(sci_label(0.5), "0.5");
        let t = linear_ticks(0.0, 1.0, 5);
        assert_eq!(t.len(), 6, "{t:?}");
        assert!(t
            .iter()
            .zip([0.0, 0.2, 0.4, 0.6, 0.8, 1.0])
            .all(|(a, b)| (a - b).abs() < 1e-12));
    }
}
