//! docs/CLI.md, the command-line reference, is `nerfpp --help` and every command's `--help`,
//! rendered by clap itself; this test keeps the file equal to them.
use clap::CommandFactory;

/// The reference as markdown: the top-level help, then one section per command (its long
/// help in a text block), at a fixed width and without the values of environment variables
/// that happen to be set where it is generated.
fn reference() -> String {
    let mut cli = super::Cli::command()
        .term_width(100)
        .max_term_width(100)
        .mut_args(|a| a.hide_env_values(true));
    cli.build();
    let mut out = String::from(
        "# nerfpp command-line reference\n\n\
         Generated from the clap definitions (`src/cli/`): each block is what `nerfpp --help` and\n\
         `nerfpp COMMAND --help` print. A test keeps this file equal to them; after changing an\n\
         option, `NERFPP_WRITE_CLI_REFERENCE=1 cargo test --bin nerfpp cli_reference` rewrites it.\n\
         What the options do together is in [USAGE.md](USAGE.md).\n\n",
    );
    let names: Vec<String> = cli
        .get_subcommands()
        .filter(|c| !c.is_hide_set() && c.get_name() != "help")
        .map(|c| c.get_name().to_string())
        .collect();
    for n in &names {
        out.push_str(&format!("- [`nerfpp {n}`](#nerfpp-{n})\n"));
    }
    out.push_str(&format!(
        "\n## `nerfpp`\n\n```text\n{}```\n",
        cli.render_long_help()
    ));
    for n in &names {
        let sub = cli.find_subcommand_mut(n).expect("a listed command");
        let sub = sub.clone().mut_args(|a| a.hide_env_values(true));
        let mut sub = sub
            .bin_name(format!("nerfpp {n}"))
            .term_width(100)
            .max_term_width(100);
        let help = sub.render_long_help().to_string();
        out.push_str(&format!("\n## `nerfpp {n}`\n\n```text\n{help}```\n"));
    }
    // Trailing spaces that clap pads some lines with are not part of what a reader sees.
    out.lines()
        .map(str::trim_end)
        .collect::<Vec<_>>()
        .join("\n")
        + "\n"
}

#[test]
fn cli_reference_equals_the_help() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/CLI.md");
    let want = reference();
    if std::env::var_os("NERFPP_WRITE_CLI_REFERENCE").is_some() {
        std::fs::write(&path, &want).expect("write docs/CLI.md");
        return;
    }
    let have = std::fs::read_to_string(&path).unwrap_or_default();
    if have != want {
        let first = have
            .lines()
            .zip(want.lines())
            .position(|(a, b)| a != b)
            .unwrap_or(have.lines().count().min(want.lines().count()));
        panic!(
            "docs/CLI.md is not the current --help (first difference at line {}: {:?} against {:?}); rewrite it with `NERFPP_WRITE_CLI_REFERENCE=1 cargo test --bin nerfpp cli_reference`",
            first + 1,
            have.lines().nth(first).unwrap_or("<end>"),
            want.lines().nth(first).unwrap_or("<end>")
        );
    }
}
