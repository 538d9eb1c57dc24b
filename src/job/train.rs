//! A training run from a dataset folder: the capture read and checked (cameras inside the unit
//! sphere), its training images and one held-out test view loaded within the image budget, and
//! the run ([`crate::train::run`]) trained or resumed into its folder.

use std::path::PathBuf;

use crate::model::Model;
use crate::scene::formats::{self, ReadOptions};
use crate::train::{load_images, LoopOptions, StepReport, TrainConfig, TrainImage};

use super::JobError;

/// A training run: the dataset, the run folder, the run's settings and how long to run.
#[derive(Clone, Debug)]
pub struct Training {
    /// A dataset in the NeRF++ layout (any format `import` reads), cameras inside the unit
    /// sphere.
    pub data: PathBuf,
    /// The run folder (model, settings, metrics, checkpoints).
    pub out: PathBuf,
    pub config: TrainConfig,
    pub options: LoopOptions,
}

impl Training {
    /// A new run of `config` on `data` into `out`, to the config's steps.
    pub fn new(data: impl Into<PathBuf>, out: impl Into<PathBuf>, config: TrainConfig) -> Self {
        Self {
            data: data.into(),
            out: out.into(),
            config,
            options: LoopOptions::default(),
        }
    }

    /// The training images and the held-out view (the test split's first), RGBA images over
    /// the colour a bounded scene's foreground is composited on.
    pub fn images(&self) -> Result<(Vec<TrainImage>, Option<TrainImage>), JobError> {
        let ds = formats::read(&self.data, formats::Format::Auto, &ReadOptions::default())?;
        ds.check_inside_sphere()?;
        let input = |why: &str| JobError::Input {
            path: self.data.clone(),
            why: why.into(),
        };
        let train = ds
            .splits
            .get("train")
            .ok_or_else(|| input("no `train` split"))?;
        let backdrop = self.config.model.background.colour().unwrap_or([1.0; 3]);
        let images = load_images(train, backdrop)?;
        if images.is_empty() {
            return Err(input("the train split has no images"));
        }
        let test = match ds.splits.get("test") {
            Some(t) if !t.is_empty() => load_images(&t[..1], backdrop)?.pop(),
            _ => None,
        };
        Ok((images, test))
    }

    /// Trains (or resumes) the run on `ctx` on `images` and the held-out `test` view (as
    /// [`Training::images`] reads them), `on_step` told of every step; returns the model.
    pub fn run(
        &self,
        ctx: &crate::gpu::Context,
        data: &(Vec<TrainImage>, Option<TrainImage>),
        on_step: &mut dyn FnMut(&StepReport),
    ) -> Result<Model, JobError> {
        self.run_on(std::slice::from_ref(ctx), data, on_step)
    }

    /// [`Training::run`] with every step spread over `ctxs` (the first holds the optimiser;
    /// see [`crate::train::run_on`]).
    pub fn run_on(
        &self,
        ctxs: &[crate::gpu::Context],
        (images, test): &(Vec<TrainImage>, Option<TrainImage>),
        on_step: &mut dyn FnMut(&StepReport),
    ) -> Result<Model, JobError> {
        Ok(crate::train::run_on(
            ctxs,
            &self.config,
            images,
            test.as_ref(),
            &self.out,
            &self.options,
            on_step,
        )?)
    }
}
