//! Data-parallel training steps: a step spread over several devices (here logical devices,
//! several contexts on one driver) is bit-identical to the same step on one device with the
//! same groups, and a device lost mid-step ends the step with a clear error.

mod common;
use common::*;
use nerfpp::model::{Model, NumericMode};
use nerfpp::nerf::data_parallel::DataParallel;
use nerfpp::nerf::train_step::AdamConfig;
use nerfpp::nerf::MlpChoice;

/// The oracle's rays four times over (128 rays: four of the tiny fixture's 32-ray quanta).
fn batch() -> (nerfpp::rays::Rays, Vec<[f32; 3]>) {
    oracle_training_batch(4)
}

/// Three steps (gradients and Adam) on `devices`; the losses of every step, the parameters
/// and the Adam state after them, as bits.
fn run(devices: &[&nerfpp::gpu::Context], model: &Model, groups: usize) -> (Vec<u64>, Vec<u32>) {
    let (rays, target) = batch();
    let mut dp = DataParallel::new(devices, model, NumericMode::Robust, MlpChoice::Auto, groups)
        .expect("trainers");
    let mut losses = Vec::new();
    for step in 0..3 {
        let l = dp
            .gradients(&rays, &target, Some(100 + step))
            .expect("gradients");
        losses.extend(l.iter().map(|x| x.to_bits()));
        dp.adam_step(&AdamConfig::default()).expect("adam");
    }
    let t = dp.primary();
    let (m, v, n) = t.optimizer_state().expect("state");
    assert_eq!(n, 3);
    let mut bits: Vec<u32> = t
        .param_arena()
        .expect("params")
        .iter()
        .flatten()
        .map(|x| x.to_bits())
        .collect();
    bits.extend(m.iter().chain(&v).flatten().map(|x| x.to_bits()));
    // Every device holds the first one's parameters after the step.
    let first = t.param_arena().expect("params");
    for (d, other) in dp.devices().iter().enumerate().skip(1) {
        assert_eq!(
            other.param_arena().expect("params"),
            first,
            "device {d} was not updated"
        );
        assert_eq!(other.step(), 3);
    }
    (losses, bits)
}

/// One device with 3 groups, two devices (groups dealt 2 + 1, then by measured speed) and
/// three (one group each): the same losses, parameters and Adam state, bit for bit. One group
/// is the plain step (a different sum: the groups' fold changes bits, not the result's size).
#[test]
fn a_step_on_several_devices_is_bit_identical_to_one_device() {
    let (Some(a), Some(b), Some(c)) = (gpu(), gpu(), gpu()) else {
        return;
    };
    let model = Model::load(&fixture("nerfnet_tiny.safetensors")).expect("model");
    let one = run(&[&a], &model, 3);
    assert!(one.1.iter().any(|b| *b != 0), "an all-zero state");
    let two = run(&[&a, &b], &model, 3);
    assert_eq!(two.0, one.0, "two devices: losses differ");
    let diff = two.1.iter().zip(&one.1).filter(|(x, y)| x != y).count();
    assert_eq!(
        diff,
        0,
        "two devices: {diff} of {} values differ",
        one.1.len()
    );
    let three = run(&[&a, &b, &c], &model, 3);
    assert_eq!(three.0, one.0, "three devices: losses differ");
    let diff = three.1.iter().zip(&one.1).filter(|(x, y)| x != y).count();
    assert_eq!(
        diff,
        0,
        "three devices: {diff} of {} values differ",
        one.1.len()
    );
    // The groups define the sum: one group is another (equally valid) order.
    let whole = run(&[&a], &model, 1);
    assert_eq!(whole.1.len(), one.1.len());
    let close = whole.0.iter().zip(&one.0).all(|(x, y)| {
        let (x, y) = (f64::from_bits(*x), f64::from_bits(*y));
        (x - y).abs() <= 1e-5 * y.abs()
    });
    assert!(
        close,
        "one group's losses are not the three groups' within 1e-5"
    );
    assert_ne!(
        whole.1, one.1,
        "the groups' sum order left every bit unchanged"
    );
    // Too many groups for the step: a clear error naming the setting.
    let (rays, target) = batch();
    let mut dp = DataParallel::new(&[&a], &model, NumericMode::Robust, MlpChoice::Auto, 5)
        .expect("trainers");
    let e = dp
        .gradients(&rays, &target, Some(1))
        .expect_err("5 groups of 128 rays")
        .to_string();
    assert!(
        e.contains("sum_groups 5") && e.contains("1 to 4 groups"),
        "{e}"
    );
}

/// A device lost in the middle of a step on one of two devices ends the step with an error
/// that says so; the first device's parameters are those before the step. The loss is
/// injected at the second device's first submission after its trainer is built (the first
/// number at which building succeeds).
#[test]
fn a_device_lost_on_one_of_two_ends_the_step_clearly() {
    let Some(a) = gpu() else { return };
    let model = Model::load(&fixture("nerfnet_tiny.safetensors")).expect("model");
    let (rays, target) = batch();
    for k in 1..=8 {
        let Some(b) = gpu_with(|d| d.inject_device_lost = Some(k)) else {
            return;
        };
        let Ok(mut dp) =
            DataParallel::new(&[&a, &b], &model, NumericMode::Robust, MlpChoice::Auto, 2)
        else {
            continue; // submission k was the trainer's own
        };
        let before = dp.primary().param_arena().expect("params");
        let e = dp
            .gradients(&rays, &target, Some(1))
            .expect_err("a lost device");
        assert!(e.to_string().contains("lost"), "{e}");
        assert_eq!(dp.primary().param_arena().expect("params"), before);
        return;
    }
    panic!("building a trainer took more than 8 submissions");
}
