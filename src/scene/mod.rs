//! Scenes: posed captures read from every common format into one [`dataset::Dataset`],
//! normalised the NeRF++ way, written as the NeRF++ layout; 4x4 text matrices; geometry helpers.

pub mod camera_file;
pub mod dataset;
pub mod formats;
pub mod geometry;
pub mod matrix_txt;
pub mod names;
pub mod nerfstudio;
pub mod path;
pub mod synth;
