//! The presets' schedules, the step cap, the learning rate over the run's horizon, and what a
//! resume checks of the run's record.

use super::{
    GridConfig, LrDecay, RaySource, Schedule, TrainConfig, DEFAULT_DECAY_FROM, DEFAULT_DECAY_TO,
};

#[test]
fn the_default_schedule_is_the_measured_one_and_official_is_the_official_loop() {
    let tiny = TrainConfig::preset("tiny").expect("tiny");
    assert_eq!(
        (tiny.n_rand, tiny.lr, tiny.schedule),
        (32, 2e-3, Schedule::Default)
    );
    let off = TrainConfig::preset_with("tiny", Schedule::Official).expect("tiny");
    assert_eq!((off.n_rand, off.lr), (1024, 5e-4));
    for p in ["small", "paper"] {
        let c = TrainConfig::preset(p).expect("preset");
        assert_eq!(
            (c.n_rand, c.lr),
            (1024, 5e-4),
            "{p}: not measured, official"
        );
    }
    assert_eq!(tiny.grid, GridConfig::default());
    assert_eq!(tiny.rays_from, RaySource::All);
    assert_eq!(off.rays_from, RaySource::Image);
    // A train.json of an older nerfpp (no schedule, no grid) reads as the official loop
    // without a grid, as it ran.
    let mut v = serde_json::to_value(&off).expect("serialises");
    let o = v.as_object_mut().expect("object");
    o.remove("schedule");
    o.remove("grid");
    o.remove("rays_from");
    o.remove("lr_decay");
    let old: TrainConfig = serde_json::from_value(v).expect("reads");
    assert_eq!(old.schedule, Schedule::Official);
    assert_eq!(old.lr_decay, LrDecay::Official);
    assert_eq!(old.grid.res, 0);
    assert_eq!(old.rays_from, RaySource::Image);
}

/// The default schedule decays to its horizon: over `iters` steps, or over `--minutes` of
/// training clock; the official one keeps the official (in effect constant) decay.
#[test]
fn the_learning_rate_decays_to_the_runs_horizon() {
    let mut c = TrainConfig::preset("tiny").expect("tiny");
    let (to, from) = (DEFAULT_DECAY_TO, DEFAULT_DECAY_FROM);
    assert_eq!(c.lr_decay, LrDecay::Horizon { to, from });
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-12 * b.abs();
    // Halfway through the decaying part: lr · √to.
    let mid = (from + 1.0) / 2.0;
    assert!(close(c.lr_at(0, 0.0), c.lr));
    let n = c.step_cap();
    assert_eq!(n, 5_000, "tiny's steps without a time budget");
    assert!(close(c.lr_at((from * n as f64) as u64, 0.0), c.lr));
    assert!(close(
        c.lr_at((mid * n as f64) as u64, 0.0),
        c.lr * to.sqrt()
    ));
    assert!(close(c.lr_at(n, 0.0), c.lr * to));
    assert!(
        close(c.lr_at(10 * n, 0.0), c.lr * to),
        "held after the horizon"
    );
    // A time horizon: the clock decides, not the step.
    c.minutes = Some(10.0);
    assert!(close(c.lr_at(1, mid * 600.0), c.lr * to.sqrt()));
    assert!(close(c.lr_at(n, 0.0), c.lr));
    assert!(close(c.lr_at(1, 600.0), c.lr * to));
    c.lr_decay = LrDecay::Horizon { to: 0.0, from };
    assert!(c.validate().is_err());
    c.lr_decay = LrDecay::Horizon { to, from: 1.0 };
    assert!(c.validate().is_err());
    let off = TrainConfig::preset_with("tiny", Schedule::Official).expect("tiny");
    assert_eq!(off.lr_decay, LrDecay::Official);
    assert!(close(
        off.lr_at(5000, 600.0),
        off.lr * 0.1f64.powf(5000.0 / 5e7)
    ));
}

/// A time budget ends a preset's run, not the preset's step count (32-ray steps on a fast
/// device reach tiny's 5,000 long before fifteen minutes); a step count given still caps it. A
/// train.json of an older nerfpp, with its step count, keeps it.
#[test]
fn a_time_budget_lifts_the_presets_step_cap() {
    let mut c = TrainConfig::preset("tiny").expect("tiny");
    assert_eq!(c.iters, None);
    assert_eq!(c.step_cap(), 5_000);
    c.minutes = Some(15.0);
    assert_eq!(c.step_cap(), u64::MAX, "the deadline ends the run");
    assert!(c.validate().is_ok());
    c.iters = Some(700);
    assert_eq!(c.step_cap(), 700);
    c.iters = Some(0);
    assert!(c.validate().is_err());
    for (p, n) in [("small", 50_000), ("paper", 500_000)] {
        let c = TrainConfig::preset(p).expect("preset");
        assert_eq!(c.step_cap(), n, "{p}");
    }
    // No preset's step count to fall back on, and no budget: refused.
    let mut other = TrainConfig::preset("tiny").expect("tiny");
    other.preset = "official".into();
    assert!(other.validate().is_err());
    other.minutes = Some(1.0);
    assert!(other.validate().is_ok());
    // train.json: `null` is the preset's horizon; an older run's number reads as its cap.
    let fresh = TrainConfig::preset("tiny").expect("tiny");
    let mut v = serde_json::to_value(&fresh).expect("serialises");
    assert_eq!(v["iters"], serde_json::Value::Null);
    v["iters"] = 5_000.into();
    let old: TrainConfig = serde_json::from_value(v).expect("reads");
    assert_eq!((old.iters, old.step_cap()), (Some(5_000), 5_000));
}

/// A resume on another device or driver goes on with a warning naming both; another MLP path
/// or dataset is refused; a run recorded before drivers were (no driver) is not warned of.
#[test]
fn a_resume_checks_what_the_run_was_recorded_on() {
    let rec = |device: &str, driver: &str, mlp: &str, data: &str| super::RunRecord {
        mlp: mlp.into(),
        device: device.into(),
        driver: driver.into(),
        dataset_sha256: data.into(),
    };
    let p = std::path::Path::new("run/train.json");
    let saved = rec("llvmpipe", "Mesa 25.0.7", "portable", "d");
    let check = |now| super::RunRecord::check_resume(&saved, &now, p);
    assert_eq!(
        check(rec("llvmpipe", "Mesa 25.0.7", "portable", "d")).unwrap(),
        None
    );
    let w = check(rec("llvmpipe", "Mesa 26.2.6", "portable", "d"))
        .unwrap()
        .expect("a warning");
    assert!(w.contains("`Mesa 25.0.7`, this is `Mesa 26.2.6`"), "{w}");
    let w = check(rec("H100", "NVIDIA 580", "portable", "d"))
        .unwrap()
        .expect("a warning");
    assert!(w.contains("`llvmpipe`, this is `H100`"), "{w}");
    assert!(check(rec("llvmpipe", "Mesa 25.0.7", "coopmat 8x8x8", "d")).is_err());
    assert!(check(rec("llvmpipe", "Mesa 25.0.7", "portable", "e")).is_err());
    let old = rec("llvmpipe", "", "portable", "d");
    let now = rec("llvmpipe", "Mesa 26.2.6", "portable", "d");
    assert_eq!(super::RunRecord::check_resume(&old, &now, p).unwrap(), None);
}
