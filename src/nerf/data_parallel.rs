//! Data-parallel training steps: a step's rays cut into a fixed number of groups, each
//! group's gradient summed from zero on whichever device records it, the groups' gradients
//! added in order on the host, one Adam step on the first device, its parameters copied to the
//! others.
//!
//! The sum is defined by the groups alone (their count, [`DataParallel::groups`], and the
//! chunk quantum), not by the devices: a step on N devices is bit-identical to the same step on
//! one device with the same groups, whichever device recorded which group (devices of the same
//! kind run the same kernels: a device whose tiles or MLP path differ sums in its own order).
//! One group on one device is [`Trainer::gradients`] itself, without the host's fold.
//!
//! What goes over the bus per step with more than one group: every group's gradient arena down
//! (16 bytes per arena entry), the sum up to the first device, and the first device's
//! parameters down and up to each other device.

use super::train_step::{AdamConfig, RangePass, Trainer};
use super::{MlpChoice, RenderError, Setting};
use crate::gpu::Context;
use crate::model::{Model, NumericMode};
use crate::nerf::occupancy::Occupancy;
use crate::rays::Rays;
use std::ops::Range;
use std::time::Instant;

/// Trainers of one model on several devices (or one), stepping as one.
pub struct DataParallel {
    devices: Vec<Trainer>,
    groups: usize,
    /// Each device's measured rays per second in the last step (1 before any step).
    speed: Vec<f64>,
    evaluated: Vec<[u64; 2]>,
    last_rays: usize,
    last: StepTimes,
}

/// Where the last step's time went.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StepTimes {
    /// Seconds from the step's start until every device had recorded its groups.
    pub record_s: f64,
    /// Seconds spent moving gradients and parameters between the host and the devices and
    /// adding the groups' gradients on the host (0 with one group on one device).
    pub exchange_s: f64,
}

/// `n` rays cut into `groups` contiguous ranges, each a whole number of `quantum`s but the
/// last, as even as that allows (the earlier ranges take the remainder).
pub fn group_ranges(
    n: usize,
    groups: usize,
    quantum: usize,
) -> Result<Vec<Range<usize>>, RenderError> {
    let units = n.div_ceil(quantum.max(1));
    if groups == 0 || groups > units {
        return Err(RenderError::setting(
            Setting::SumGroups,
            groups,
            format!(
                "a step of {n} rays holds 1 to {units} groups (whole multiples of {quantum} rays, \
                 this model's weight-gradient blocks)"
            ),
        ));
    }
    let (base, extra) = (units / groups, units % groups);
    let mut start = 0;
    Ok((0..groups)
        .map(|g| {
            let len = (base + usize::from(g < extra)) * quantum;
            let r = start..(start + len).min(n);
            start += len;
            r
        })
        .collect())
}

/// Groups `0..groups` dealt to devices in contiguous runs, in proportion to their speeds.
pub fn deal(groups: usize, speed: &[f64]) -> Vec<Range<usize>> {
    let total: f64 = speed.iter().sum();
    let mut cum = 0.0;
    let mut start = 0;
    speed
        .iter()
        .enumerate()
        .map(|(d, s)| {
            cum += s;
            let end = if d + 1 == speed.len() {
                groups
            } else {
                ((groups as f64 * cum / total).round() as usize).clamp(start, groups)
            };
            let r = start..end;
            start = end;
            r
        })
        .collect()
}

impl DataParallel {
    /// One trainer of `model` per context (a context named twice is two logical devices),
    /// a step cut into `groups`.
    pub fn new(
        ctxs: &[&Context],
        model: &Model,
        numeric: NumericMode,
        mlp: MlpChoice,
        groups: usize,
    ) -> Result<Self, RenderError> {
        assert!(!ctxs.is_empty(), "at least one device");
        if groups == 0 {
            return Err(RenderError::setting(
                Setting::SumGroups,
                0,
                "at least one group",
            ));
        }
        let devices = ctxs
            .iter()
            .map(|c| Trainer::with_options(c, model, numeric, mlp))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(DataParallel {
            speed: vec![1.0; devices.len()],
            devices,
            groups,
            evaluated: Vec::new(),
            last_rays: 0,
            last: StepTimes::default(),
        })
    }

    /// Groups a step is cut into (the sum's definition).
    pub fn groups(&self) -> usize {
        self.groups
    }

    /// The devices' trainers; the first holds the Adam state.
    pub fn devices(&self) -> &[Trainer] {
        &self.devices
    }

    /// The first device's trainer (parameters, Adam state, checkpoints).
    pub fn primary(&self) -> &Trainer {
        &self.devices[0]
    }

    /// Applies `f` to every device's trainer (a setting all of them must share).
    pub fn for_each(
        &mut self,
        mut f: impl FnMut(&mut Trainer) -> Result<(), RenderError>,
    ) -> Result<(), RenderError> {
        self.devices.iter_mut().try_for_each(&mut f)
    }

    /// Where the last step's time went.
    pub fn last_times(&self) -> StepTimes {
        self.last
    }

    /// The occupancy grid every device leaves samples out by.
    pub fn set_occupancy(&mut self, grid: Option<Occupancy>) -> Result<(), RenderError> {
        self.for_each(|t| t.set_occupancy(grid.clone()))
    }

    /// Restores Adam state (on the first device) and the step count (on all).
    pub fn set_optimizer_state(
        &mut self,
        m: &[[f32; 4]],
        v: &[[f32; 4]],
        step: u32,
    ) -> Result<(), RenderError> {
        self.devices[0].set_optimizer_state(m, v, step)?;
        let params = self.devices[0].param_arena()?;
        for t in &mut self.devices[1..] {
            t.set_param_arena(&params, step)?;
        }
        Ok(())
    }

    /// The step's gradient in the first device's arena, each level's loss returned (as
    /// [`Trainer::gradients`]).
    pub fn gradients(
        &mut self,
        rays: &Rays,
        target: &[[f32; 3]],
        seed: Option<u32>,
    ) -> Result<Vec<f64>, RenderError> {
        let t0 = Instant::now();
        let n = rays.len();
        self.last_rays = n;
        if self.groups == 1 && self.devices.len() == 1 {
            let losses = self.devices[0].gradients(rays, target, seed)?;
            self.evaluated = self.devices[0].evaluated().to_vec();
            self.last = StepTimes {
                record_s: t0.elapsed().as_secs_f64(),
                exchange_s: 0.0,
            };
            return Ok(losses);
        }
        let ranges = self.ranges(n)?;
        let dealt = deal(self.groups, &self.speed);
        type Out = Result<(Vec<(RangePass, Vec<[f32; 4]>)>, f64, f64), RenderError>;
        let outs: Vec<Out> = std::thread::scope(|s| {
            let handles: Vec<_> = self
                .devices
                .iter_mut()
                .zip(&dealt)
                .map(|(t, mine)| {
                    let ranges = &ranges[mine.clone()];
                    s.spawn(move || -> Out {
                        let (start, mut exchange) = (Instant::now(), 0.0);
                        let mut done = Vec::with_capacity(ranges.len());
                        for r in ranges {
                            let pass = t.range_gradients(rays, target, seed, r.clone())?;
                            let x = Instant::now();
                            done.push((pass, t.gradient_arena()?));
                            exchange += x.elapsed().as_secs_f64();
                        }
                        Ok((done, start.elapsed().as_secs_f64(), exchange))
                    })
                })
                .collect();
            handles
                .into_iter()
                .map(|h| h.join().expect("a device's thread panicked"))
                .collect()
        });
        let record_s = t0.elapsed().as_secs_f64();
        let mut passes = Vec::with_capacity(self.groups);
        let mut exchange_s = 0.0f64;
        for (d, out) in outs.into_iter().enumerate() {
            let (done, seconds, exchange) = out?;
            let rays_done: usize = ranges[dealt[d].clone()].iter().map(|r| r.len()).sum();
            if rays_done > 0 {
                self.speed[d] = rays_done as f64 / seconds.max(1e-9);
            }
            exchange_s = exchange_s.max(exchange);
            passes.extend(done);
        }
        let fold = Instant::now();
        // The groups' gradients added in order, in f32 (as the device adds them).
        let mut grads = passes.iter().map(|(_, g)| g);
        let mut total = grads.next().expect("one group at least").clone();
        for g in grads {
            for (t, x) in total.iter_mut().zip(g) {
                for k in 0..4 {
                    t[k] += x[k];
                }
            }
        }
        self.devices[0].set_gradient_arena(&total)?;
        let levels = passes[0].0.sq_err.len();
        let step = RangePass {
            sq_err: (0..levels)
                .map(|m| {
                    passes
                        .iter()
                        .flat_map(|(p, _)| p.sq_err[m].iter().copied())
                        .collect()
                })
                .collect(),
            evaluated: (0..levels)
                .map(|m| {
                    passes.iter().fold([0, 0], |a, (p, _)| {
                        [a[0] + p.evaluated[m][0], a[1] + p.evaluated[m][1]]
                    })
                })
                .collect(),
        };
        self.evaluated = step.evaluated.clone();
        self.last = StepTimes {
            record_s,
            exchange_s: exchange_s + fold.elapsed().as_secs_f64(),
        };
        Ok(step.losses(n))
    }

    /// Samples the last step's forward evaluated, per level and volume.
    pub fn evaluated(&self) -> &[[u64; 2]] {
        &self.evaluated
    }

    /// The share of the last step's samples its forward evaluated (1 without a grid).
    pub fn evaluated_share(&self) -> f64 {
        self.devices[0].evaluated_share_of(&self.evaluated, self.last_rays)
    }

    /// Adam steps taken so far.
    pub fn step(&self) -> u32 {
        self.devices[0].step()
    }

    /// Checks a step of `n` rays against the chunking and the groups.
    pub fn check_batch(&self, n: usize) -> Result<(), RenderError> {
        if self.groups > 1 || self.devices.len() > 1 {
            self.ranges(n).map(|_| ())
        } else {
            self.devices[0].check_batch(n)
        }
    }

    /// The groups of a step of `n` rays, checked against the chunking.
    fn ranges(&self, n: usize) -> Result<Vec<Range<usize>>, RenderError> {
        self.devices[0].check_batch(n)?;
        group_ranges(n, self.groups, self.devices[0].chunk_quantum())
    }

    /// One Adam step on the first device; its parameters then reach every other device.
    pub fn adam_step(&mut self, adam: &AdamConfig) -> Result<(), RenderError> {
        self.devices[0].adam_step(adam)?;
        if self.devices.len() > 1 {
            let x = Instant::now();
            let params = self.devices[0].param_arena()?;
            let step = self.devices[0].step();
            for t in &mut self.devices[1..] {
                t.set_param_arena(&params, step)?;
            }
            self.last.exchange_s += x.elapsed().as_secs_f64();
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn groups_are_whole_quanta_covering_the_step() {
        let r = group_ranges(100, 3, 8).expect("ranges");
        assert_eq!(r, vec![0..40, 40..72, 72..100]);
        assert!(
            group_ranges(100, 14, 8).is_err(),
            "13 quanta hold at most 13 groups"
        );
        assert!(group_ranges(100, 0, 8).is_err());
        assert_eq!(group_ranges(5, 5, 1).expect("ranges").len(), 5);
    }

    #[test]
    fn groups_are_dealt_in_proportion_to_speed() {
        assert_eq!(deal(3, &[1.0, 1.0]), vec![0..2, 2..3]);
        assert_eq!(deal(4, &[3.0, 1.0]), vec![0..3, 3..4]);
        assert_eq!(deal(2, &[1.0, 1.0, 1.0]), vec![0..1, 1..1, 1..2]);
        assert_eq!(deal(5, &[1.0]), vec![0..5]);
    }
}
