//! `train --help` against the settings it states.
use clap::CommandFactory;

/// `train --help` states the tiny preset's step settings, the evaluation rule and every
/// preset's step count; they are the presets' own (`TrainConfig::preset_with`), not a copy
/// that can fall behind them.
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
    let want = format!("fewer than {}", r / 100);
    assert!(
        help.contains(&want),
        "`{want}` not in train --help:\n{help}"
    );
    let want = format!("{}-ray steps every {}", tiny.n_rand, tiny.eval_every);
    assert!(
        help.contains(&want),
        "`{want}` not in train --help:\n{help}"
    );
    // --iters states each preset's own step count.
    let thousands = |n: u64| match n {
        n if n >= 1000 => format!("{},{:03}", n / 1000, n % 1000),
        n => n.to_string(),
    };
    // --preset states the rays a budget must buy a larger preset (PICK_RAYS, in millions).
    let want = format!(
        "would see {:.0} million rays",
        nerfpp::train::PICK_RAYS / 1e6
    );
    assert!(
        help.contains(&want),
        "`{want}` not in train --help:\n{help}"
    );
    for name in ["tiny", "small", "paper"] {
        let steps = nerfpp::train::TrainConfig::preset_steps(name).expect("preset");
        let want = format!("{name} {}", thousands(steps));
        assert!(
            help.contains(&want),
            "`{want}` not in train --help:\n{help}"
        );
    }
}
