//! `nerfpp bench --suite` (the library's [`nerfpp::job::suite`], its table printed and its
//! report written) and `bench --compare` (reports side by side: a markdown table and a chart).

use std::path::PathBuf;

use anyhow::Context as _;

use super::BenchArgs;

pub fn suite(args: &BenchArgs) -> anyhow::Result<()> {
    let ctx = args.device.context()?;
    let json = args
        .json
        .clone()
        .unwrap_or_else(|| PathBuf::from("bench_suite.json"));
    let report = nerfpp::job::suite::run(
        &ctx,
        args.repeats,
        &super::progress::Stderr,
        &|i, n, name| eprintln!("suite case {}/{n}: {name} ...", i + 1),
    )?;
    let text = serde_json::to_string_pretty(&report)?;
    nerfpp::io::write_atomic(&json, text.as_bytes())
        .with_context(|| format!("cannot write {}", json.display()))?;
    print!(
        "{}",
        nerfpp::job::suite::markdown(&[(label(&json), &report)])
    );
    println!(
        "report      {} (compare machines: nerfpp bench --compare A.json B.json)",
        json.display()
    );
    Ok(())
}

pub fn compare(args: &BenchArgs) -> anyhow::Result<()> {
    let reports = args
        .compare
        .iter()
        .map(|p| nerfpp::job::suite::read(p))
        .collect::<Result<Vec<_>, _>>()?;
    let files: Vec<_> = args
        .compare
        .iter()
        .map(|p| p.as_path())
        .zip(&reports)
        .collect();
    nerfpp::job::suite::check_same_suite(&files)?;
    let labelled: Vec<(String, &nerfpp::job::suite::Report)> = args
        .compare
        .iter()
        .map(|p| label(p))
        .zip(&reports)
        .collect();
    print!("{}", nerfpp::job::suite::markdown(&labelled));
    let drawn = nerfpp::job::suite::chart(&args.chart, &labelled)?;
    println!(
        "chart       {}{}",
        args.chart.display(),
        super::progress::no_font(drawn.has_font)
    );
    Ok(())
}

/// A report's name in the table: its file's stem.
fn label(p: &std::path::Path) -> String {
    p.file_stem().map_or_else(
        || p.display().to_string(),
        |s| s.to_string_lossy().into_owned(),
    )
}
