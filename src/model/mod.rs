//! NeRF++ models: architecture ([`ModelConfig`]) and weights ([`Model`]) in the official
//! parameter naming, loaded from and saved to safetensors.

mod config;
mod init;
mod load;
pub mod pth;
mod weights;

pub use config::{Background, ModelConfig, NumericMode, Volume, REMAP_WIDTH};
pub use init::SplitMix64;
pub use load::{hex, LoadedModel};
pub use weights::{Linear, MlpNet, Model, ModelError, NerfNet};
