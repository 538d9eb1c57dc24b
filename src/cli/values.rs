//! The value types of the command line's flags (clap value enums) and their conversions to
//! the library's types, which do not use clap.

/// `--numeric` (the library's [`nerfpp::model::NumericMode`]; the library does not use clap).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum NumericArg {
    /// The official PyTorch code's arithmetic, quirks included.
    Official,
    /// Principled where the official arithmetic breaks (docs/USAGE.md, "Numeric modes").
    Robust,
}

impl From<NumericArg> for nerfpp::model::NumericMode {
    fn from(a: NumericArg) -> Self {
        match a {
            NumericArg::Official => Self::Official,
            NumericArg::Robust => Self::Robust,
        }
    }
}

/// A colour flag's value: `white`, `black` or `r,g,b` in [0, 1] (linear, as the images are
/// composited).
pub fn parse_rgb(flag: &str, s: &str) -> anyhow::Result<[f32; 3]> {
    match s.trim() {
        "white" => return Ok([1.0; 3]),
        "black" => return Ok([0.0; 3]),
        _ => {}
    }
    let bad = || anyhow::anyhow!("{flag} `{s}`: expected white, black or r,g,b in [0, 1]");
    let v: Vec<f32> = s
        .split(',')
        .map(|t| t.trim().parse::<f32>())
        .collect::<Result<_, _>>()
        .map_err(|_| bad())?;
    anyhow::ensure!(
        v.len() == 3 && v.iter().all(|x| (0.0..=1.0).contains(x)),
        bad()
    );
    Ok([v[0], v[1], v[2]])
}

/// `train --schedule` ([`nerfpp::train::Schedule`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum ScheduleArg {
    Default,
    Official,
}

impl From<ScheduleArg> for nerfpp::train::Schedule {
    fn from(s: ScheduleArg) -> Self {
        match s {
            ScheduleArg::Default => Self::Default,
            ScheduleArg::Official => Self::Official,
        }
    }
}

/// `train --rays-from` ([`nerfpp::train::RaySource`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum RaySourceArg {
    Image,
    All,
}

impl From<RaySourceArg> for nerfpp::train::RaySource {
    fn from(s: RaySourceArg) -> Self {
        match s {
            RaySourceArg::Image => Self::Image,
            RaySourceArg::All => Self::All,
        }
    }
}

/// `--mlp` ([`nerfpp::nerf::MlpChoice`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum MlpArg {
    /// Cooperative matrices where the device has a usable fp16 shape, else layered on Mesa
    /// 26+ lavapipe, else portable.
    Auto,
    /// Plain fp32 FMA loops (runs everywhere, lavapipe included).
    Portable,
    /// VK_KHR_cooperative_matrix (fp16 operands, fp32 sums); an error without a usable shape.
    Coopmat,
    /// fp32, one straight-line dispatch per layer (same numbers as portable; the default on
    /// Mesa 26+ lavapipe).
    Layered,
}

impl From<MlpArg> for nerfpp::nerf::MlpChoice {
    fn from(a: MlpArg) -> Self {
        match a {
            MlpArg::Auto => Self::Auto,
            MlpArg::Portable => Self::Portable,
            MlpArg::Coopmat => Self::Coopmat,
            MlpArg::Layered => Self::Layered,
        }
    }
}

/// `import --format` ([`nerfpp::scene::formats::Format`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum FormatArg {
    Auto,
    Nerfpp,
    Camdict,
    Blender,
    Llff,
    Colmap,
}

impl From<FormatArg> for nerfpp::scene::formats::Format {
    fn from(a: FormatArg) -> Self {
        match a {
            FormatArg::Auto => Self::Auto,
            FormatArg::Nerfpp => Self::Nerfpp,
            FormatArg::Camdict => Self::Camdict,
            FormatArg::Blender => Self::Blender,
            FormatArg::Llff => Self::Llff,
            FormatArg::Colmap => Self::Colmap,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum PathFormat {
    Nerfpp,
    Nerfstudio,
}

/// A count that must be at least 1 (a flag's value parser).
pub(super) fn positive(s: &str) -> Result<usize, String> {
    match s.trim().parse::<usize>() {
        Ok(n) if n >= 1 => Ok(n),
        Ok(_) => Err("must be at least 1".into()),
        Err(e) => Err(e.to_string()),
    }
}

/// A tolerance in [0, 1] (`--pixel-interp`).
pub(super) fn interp_tolerance(s: &str) -> Result<f32, String> {
    match s.parse::<f32>() {
        Ok(x) if (0.0..=1.0).contains(&x) => Ok(x),
        Ok(_) => Err("must be a tolerance in [0, 1] (colour and opacity span; 0: none)".into()),
        Err(e) => Err(e.to_string()),
    }
}

/// A positive, finite number of seconds (`--seconds-per-frame`).
pub(super) fn positive_seconds(s: &str) -> Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(x) if x > 0.0 && x.is_finite() => Ok(x),
        Ok(_) => Err("must be a positive, finite number of seconds".into()),
        Err(e) => Err(e.to_string()),
    }
}
