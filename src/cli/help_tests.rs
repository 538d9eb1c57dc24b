//! `train --help` against the settings it states.
use clap::CommandFactory;

/// `train --help` states the tiny preset's step settings; they are the preset's own
/// (`TrainConfig::preset_with`), not a copy that can fall behind it.
#[test]
fn the_schedule_help_states_the_presets_own_settings() {
    let mut cmd = super::Cli::command();
    let train = cmd.find_subcommand_mut("train").expect("train");
    let help = train.render_long_help().to_string();
    let help = help.split_whitespace().collect::<Vec<_>>().join(" ");
    let tiny = nerfpp::train::TrainConfig::preset("tiny").expect("tiny");
    let want = format!("tiny: {} rays at lr {:e}", tiny.n_rand, tiny.lr);
    assert!(
        help.contains(&want),
        "`{want}` not in train --help:\n{help}"
    );
    let off = nerfpp::train::TrainConfig::preset_with("tiny", nerfpp::train::Schedule::Official)
        .expect("tiny");
    let want = format!("{} rays at {:e}", off.n_rand, off.lr).replace("1024", "1,024");
    assert!(
        help.contains(&want),
        "`{want}` not in train --help:\n{help}"
    );
    let r = nerfpp::train::EVAL_EVERY_RAYS;
    let want = format!("every {},{:03} rays", r / 1000, r % 1000);
    assert!(
        help.contains(&want),
        "`{want}` not in train --help:\n{help}"
    );
    let want = format!("32-ray steps every {}", r / 32);
    assert!(
        help.contains(&want),
        "`{want}` not in train --help:\n{help}"
    );
}
