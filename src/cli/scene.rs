//! `nerfpp import`, `inspect`, `path` and `synth`: captures in, NeRF++ layouts out.

use std::path::Path;

use anyhow::Context as _;
use indicatif::{ProgressBar, ProgressStyle};

use super::{ImportArgs, InspectArgs, PathArgs, PathKind, SynthArgs};
use nerfpp::scene::dataset::Dataset;
use nerfpp::scene::formats::{self, ReadOptions};
use nerfpp::scene::geometry::centre;

fn bar(total: usize, what: &str) -> ProgressBar {
    let pb = ProgressBar::new(total as u64);
    pb.set_style(
        ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} {elapsed_precise} ETA {eta}")
            .expect("valid template")
            .progress_chars("=> "),
    );
    pb.set_message(what.to_string());
    pb
}

/// Refuses an `out` that is, or holds, what a command reads: the folder `src` (`what`, the
/// capture or the dataset) or any image or mask of `ds`. Replacing `out` would remove the
/// command's own input.
fn not_over_inputs(out: &Path, src: &Path, what: &str, ds: &Dataset) -> anyhow::Result<()> {
    let Ok(o) = std::fs::canonicalize(out) else {
        return Ok(()); // a new folder holds nothing yet
    };
    let inside = |p: &Path| std::fs::canonicalize(p).is_ok_and(|p| p.starts_with(&o));
    anyhow::ensure!(
        !inside(src),
        "--out {} is {what} {} or holds it: write to a folder of its own",
        out.display(),
        src.display()
    );
    let views = ds.views().map(|(_, v)| v);
    if let Some(f) = views
        .flat_map(|v| [&v.image, &v.mask].into_iter().flatten())
        .find(|f| inside(f))
    {
        anyhow::bail!(
            "--out {} holds {}, which this command reads: write to a folder of its own",
            out.display(),
            f.display()
        );
    }
    Ok(())
}

/// Writes a whole output folder: refused where `out` exists and is not empty unless
/// `overwrite`; `write` fills a fresh folder beside it, which then takes `out`'s place
/// (`nerfpp::io::staged`): nothing is merged into older output, and a killed command leaves
/// the old folder as it was.
fn write_folder<T>(
    out: &Path,
    overwrite: bool,
    write: impl FnOnce(&Path) -> anyhow::Result<T>,
) -> anyhow::Result<T> {
    let staged = nerfpp::io::staged::StagedDir::begin(out, overwrite)?;
    let t = write(staged.path())?;
    staged.commit()?;
    Ok(t)
}

pub fn import(a: ImportArgs) -> anyhow::Result<()> {
    anyhow::ensure!(a.downscale >= 1, "--downscale must be ≥ 1");
    let opts = ReadOptions {
        downscale: a.downscale,
        background: super::parse_rgb("--background", &a.background)?,
    };
    let format = match a.format.into() {
        formats::Format::Auto => formats::detect(&a.src)?,
        f => f,
    };
    let mut ds = formats::read(&a.src, format, &opts)?;
    // The official COLMAP scripts always normalise, nerfstudio scales by default: so does
    // import, except for the layouts that are NeRF++-normalised already.
    let already = matches!(format, formats::Format::Nerfpp | formats::Format::Camdict);
    let normalize = a.normalize || (!a.no_normalize && !already);
    if normalize {
        ds.normalize(a.target_radius);
        eprintln!(
            "normalised ({:?} cameras; --no-normalize keeps the capture's frame): mean centre to the origin, farthest camera at {:.3}",
            format,
            a.target_radius / 1.1
        );
    }
    ds.check_inside_sphere()?;
    not_over_inputs(&a.out, &a.src, "the capture", &ds)?;
    let total: usize = ds.splits.values().map(Vec::len).sum();
    let pb = bar(total, "import");
    write_folder(&a.out, a.overwrite, |dir| {
        Ok(formats::nerfpp::write(
            &ds,
            dir,
            opts.background,
            &|d, _| pb.set_position(d as u64),
        )?)
    })?;
    pb.finish_and_clear();
    for w in &ds.warnings {
        eprintln!("warning: {w}");
    }
    println!(
        "imported {} views ({}) -> {}",
        total,
        ds.splits
            .iter()
            .map(|(s, v)| format!("{s} {}", v.len()))
            .collect::<Vec<_>>()
            .join(", "),
        a.out.display()
    );
    Ok(())
}

/// The summary `inspect` prints.
pub fn summary(ds: &Dataset) -> String {
    let mut out = String::new();
    for (split, views) in &ds.splits {
        let Some(first) = views.first() else {
            out += &format!("{split:<12}    0 views\n");
            continue;
        };
        let radii: Vec<f64> = views
            .iter()
            .map(|v| centre(&v.c2w))
            .map(|c| (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt())
            .collect();
        let (rmin, rmax) = (
            radii.iter().copied().fold(f64::INFINITY, f64::min),
            radii.iter().copied().fold(0.0, f64::max),
        );
        let with_img = views.iter().filter(|v| v.image.is_some()).count();
        let masks = views.iter().filter(|v| v.mask.is_some()).count();
        out += &format!(
            "{split:<12} {:>4} views  {}x{}  images {with_img}  masks {masks}  camera radius {rmin:.3}..{rmax:.3}  focal {:.1}\n",
            views.len(),
            first.width,
            first.height,
            first.intrinsics[0][0]
        );
    }
    out
}

/// Top and side views of the camera centres and viewing directions against the unit sphere.
fn plot(ds: &Dataset, path: &std::path::Path, dir: &std::path::Path) -> anyhow::Result<()> {
    let marks: Vec<nerfpp::plot::CameraMark> = ds
        .views()
        .map(|(split, v)| nerfpp::plot::CameraMark {
            split: split.to_string(),
            centre: centre(&v.c2w),
            forward: [v.c2w[0][2], v.c2w[1][2], v.c2w[2][2]],
        })
        .collect();
    let name = dir.file_name().map_or_else(
        || dir.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    );
    let title = format!(
        "cameras of {name}: {} views, in the scene's units (the unit sphere is the foreground)",
        marks.len()
    );
    let drawn = nerfpp::plot::cameras_png(path, &title, &marks)
        .with_context(|| format!("cannot write {}", path.display()))?;
    if !drawn.has_font {
        eprintln!(
            "{}: no TrueType font found: drawn without text (set NERFPP_FONT)",
            path.display()
        );
    }
    Ok(())
}

pub fn inspect(a: InspectArgs) -> anyhow::Result<()> {
    let ds = formats::read(&a.dir, formats::Format::Auto, &ReadOptions::default())?;
    print!("{}", summary(&ds));
    let outside: Vec<String> = ds
        .views()
        .filter(|(_, v)| {
            let c = centre(&v.c2w);
            c[0] * c[0] + c[1] * c[1] + c[2] * c[2] >= 1.0
        })
        .map(|(s, v)| format!("{s}/{}", v.name))
        .collect();
    if !outside.is_empty() {
        println!(
            "warning: {} cameras outside the unit sphere (first: {}); import with --normalize",
            outside.len(),
            outside[0]
        );
    }
    for w in &ds.warnings {
        println!("warning: {w}");
    }
    let png = a.plot.unwrap_or_else(|| a.dir.join("cameras.png"));
    plot(&ds, &png, &a.dir)?;
    println!(
        "camera plot (from above: x-z, from the side: x-y; blue train, red test, green path) -> {}",
        png.display()
    );
    Ok(())
}

pub fn path(a: PathArgs) -> anyhow::Result<()> {
    let ds = formats::read(&a.data, formats::Format::Auto, &ReadOptions::default())?;
    not_over_inputs(&a.out, &a.data, "the dataset", &ds)?;
    let reference = ds
        .splits
        .get("train")
        .or_else(|| ds.splits.values().next())
        .context("the dataset has no views")?;
    let views = match a.kind {
        PathKind::Orbit | PathKind::Spiral => nerfpp::scene::path::orbit(
            reference,
            a.frames,
            a.kind == PathKind::Spiral,
            a.radius_scale,
        ),
        PathKind::Interpolate => {
            anyhow::ensure!(
                !a.keys.is_empty(),
                "`path interpolate` needs --keys NAME,NAME,... (views of the train split)"
            );
            let keys: Vec<_> = a
                .keys
                .iter()
                .map(|k| {
                    reference
                        .iter()
                        .find(|v| &v.name == k)
                        .with_context(|| format!("no train view named `{k}`"))
                })
                .collect::<Result<_, _>>()?;
            nerfpp::scene::path::interpolate(&keys, a.frames)
        }
    };
    let mut out = Dataset::default();
    out.splits.insert("camera_path".into(), views);
    out.check_inside_sphere()?;
    if a.format == super::PathFormat::Nerfstudio {
        nerfpp::video::check_fps(a.fps)?;
        let json =
            nerfpp::scene::nerfstudio::camera_path_json(&out.splits["camera_path"], a.fps, None);
        anyhow::ensure!(
            a.out.file_name().is_some_and(|n| n != "scene.json"),
            "{}: a camera path is never written as a dataset's scene.json",
            a.out.display()
        );
        anyhow::ensure!(
            a.overwrite || std::fs::symlink_metadata(&a.out).is_err(),
            "{}: exists; pass --overwrite to replace it, or write to another file",
            a.out.display()
        );
        nerfpp::io::write_atomic(&a.out, serde_json::to_string_pretty(&json)?.as_bytes())
            .with_context(|| format!("cannot write {}", a.out.display()))?;
        println!(
            "{} frames -> {} (nerfstudio camera path)",
            a.frames,
            a.out.display()
        );
        return Ok(());
    }
    write_folder(&a.out, a.overwrite, |dir| {
        Ok(formats::nerfpp::write(&out, dir, [1.0; 3], &|_, _| {})?)
    })?;
    println!(
        "{} camera_path frames -> {}",
        a.frames,
        a.out.join("camera_path").display()
    );
    Ok(())
}

pub fn synth(a: SynthArgs) -> anyhow::Result<()> {
    let opts = nerfpp::scene::synth::SynthOptions {
        width: a.width,
        height: a.height,
        n_train: a.train,
        n_test: a.test,
        n_path: a.path,
        seed: a.seed,
    };
    anyhow::ensure!(
        a.width > 0 && a.height > 0 && a.train > 0,
        "--width, --height and --train must be positive"
    );
    let pb = bar(a.train + a.test, "synth");
    let ds = write_folder(&a.out, a.overwrite, |dir| {
        Ok(nerfpp::scene::synth::write(&opts, dir, &|d, _| {
            pb.set_position(d as u64)
        })?)
    })?;
    pb.finish_and_clear();
    print!("{}", summary(&ds));
    println!("built-in scene (seed {}) -> {}", a.seed, a.out.display());
    Ok(())
}
