//! A job's error: what failed, in the library's terms (a setting by its library name, a file by
//! its path), with the error of the layer it came from kept whole, so that the command line can
//! name a setting by its flag and add its advice ([`JobError::layer`]).

use std::path::PathBuf;

use crate::nerf::RenderError;

#[derive(Debug, thiserror::Error)]
pub enum JobError {
    #[error(transparent)]
    Render(#[from] RenderError),
    #[error(transparent)]
    Gpu(#[from] crate::gpu::GpuError),
    #[error(transparent)]
    Dataset(#[from] crate::scene::dataset::DatasetError),
    #[error(transparent)]
    Frames(#[from] crate::frames_record::FramesError),
    #[error(transparent)]
    Model(#[from] crate::model::ModelError),
    #[error(transparent)]
    Matrix(#[from] crate::scene::matrix_txt::MatrixError),
    #[error(transparent)]
    Metric(#[from] crate::metrics::MetricError),
    #[error(transparent)]
    Plot(#[from] crate::plot::PlotError),
    #[error(transparent)]
    Rays(#[from] crate::rays_json::RaysJsonError),
    #[error(transparent)]
    Twin(#[from] crate::reference::render::TwinError),
    /// What the job was doing (a view, a frame, a file), and what went wrong there.
    #[error("{what}: {cause}")]
    In { what: String, cause: Box<JobError> },
    /// An input file (a camera, a path, a dataset) the job cannot use, and why.
    #[error("{}: {why}", path.display())]
    Input { path: PathBuf, why: String },
    /// A file the job could not write.
    #[error("cannot write {}: {cause}", path.display())]
    Write {
        path: PathBuf,
        cause: std::io::Error,
    },
}

impl JobError {
    /// `self` inside `what` (a view's name, a file).
    pub fn within(self, what: impl std::fmt::Display) -> Self {
        JobError::In {
            what: what.to_string(),
            cause: Box::new(self),
        }
    }

    /// The error of the layer it came from (the innermost of [`JobError::In`]), for a caller
    /// that words a layer's errors its own way; `None` for the job's own variants.
    pub fn layer(&self) -> Option<&(dyn std::error::Error + 'static)> {
        Some(match self {
            JobError::Render(e) => e,
            JobError::Gpu(e) => e,
            JobError::Dataset(e) => e,
            JobError::Frames(e) => e,
            JobError::Model(e) => e,
            JobError::Matrix(e) => e,
            JobError::Metric(e) => e,
            JobError::Plot(e) => e,
            JobError::Rays(e) => e,
            JobError::Twin(e) => e,
            JobError::In { cause, .. } => return cause.layer(),
            JobError::Input { .. } | JobError::Write { .. } => return None,
        })
    }

    /// A setting that cannot be used ([`RenderError::setting`]).
    pub fn setting(
        setting: crate::nerf::Setting,
        value: impl ToString,
        why: impl Into<String>,
    ) -> Self {
        JobError::Render(RenderError::setting(setting, value, why))
    }

    /// [`JobError::Write`] of `path`.
    pub fn write(path: &std::path::Path) -> impl FnOnce(std::io::Error) -> Self + '_ {
        move |cause| JobError::Write {
            path: path.into(),
            cause,
        }
    }
}
