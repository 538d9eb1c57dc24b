//! Weights of a NeRF++ model in the official parameter naming
//! (`net_{level}.{fg,bg}_net.{base_layers.i.0,sigma_layers.0,base_remap_layers.0,rgb_layers.{0,2}}.{weight,bias}`),
//! read from safetensors with the architecture in the metadata (`config`), or inferred from shapes.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use safetensors::{Dtype, SafeTensors};

use super::config::{Background, ModelConfig, Volume, REMAP_WIDTH};

/// Why a model file could not be used. Every variant names the file and, where one is at
/// fault, the tensor.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    #[error("{path}: cannot read: {cause}")]
    Io {
        path: PathBuf,
        cause: std::io::Error,
    },
    #[error("{path}: not a safetensors file: {reason}")]
    Format { path: PathBuf, reason: String },
    #[error("{path}: tensor `{tensor}` is missing")]
    Missing { path: PathBuf, tensor: String },
    #[error("{path}: tensor `{tensor}` has shape {found:?}, expected {expected:?}")]
    Shape {
        path: PathBuf,
        tensor: String,
        found: Vec<usize>,
        expected: Vec<usize>,
    },
    #[error("{path}: tensor `{tensor}` has dtype {found}, expected F32")]
    Dtype {
        path: PathBuf,
        tensor: String,
        found: String,
    },
    #[error("{path}: tensor `{tensor}` holds a non-finite value ({value}) at flat index {index}")]
    NonFinite {
        path: PathBuf,
        tensor: String,
        index: usize,
        value: f32,
    },
    #[error("{path}: metadata `config` is invalid: {reason}")]
    Config { path: PathBuf, reason: String },
    #[error("{path}: unexpected tensor `{tensor}` (not part of a NeRF++ model)")]
    Unexpected { path: PathBuf, tensor: String },
    #[error("{path}: {reason}")]
    Checkpoint { path: PathBuf, reason: String },
}

/// One `nn.Linear`: `y = x·Wᵀ + b`, `weight` row-major `[n_out][n_in]`.
#[derive(Clone, Debug, PartialEq)]
pub struct Linear {
    pub n_in: usize,
    pub n_out: usize,
    pub weight: Vec<f32>,
    pub bias: Vec<f32>,
}

impl Linear {
    pub fn zeros(n_in: usize, n_out: usize) -> Self {
        Self {
            n_in,
            n_out,
            weight: vec![0.0; n_in * n_out],
            bias: vec![0.0; n_out],
        }
    }
}

/// The official `MLPNet` of one volume.
#[derive(Clone, Debug, PartialEq)]
pub struct MlpNet {
    pub base: Vec<Linear>,
    pub sigma: Linear,
    pub remap: Linear,
    pub rgb0: Linear,
    pub rgb2: Linear,
}

impl MlpNet {
    /// Layers in the canonical order used by the GPU parameter arena and the model file.
    pub fn layers(&self) -> Vec<&Linear> {
        let mut v: Vec<&Linear> = self.base.iter().collect();
        v.extend([&self.sigma, &self.remap, &self.rgb0, &self.rgb2]);
        v
    }
    fn layers_mut(&mut self) -> Vec<&mut Linear> {
        let mut v: Vec<&mut Linear> = self.base.iter_mut().collect();
        v.extend([
            &mut self.sigma,
            &mut self.remap,
            &mut self.rgb0,
            &mut self.rgb2,
        ]);
        v
    }
    /// Official tensor-name stems, in the order of [`MlpNet::layers`].
    pub fn layer_names(depth: usize) -> Vec<String> {
        let mut v: Vec<String> = (0..depth).map(|i| format!("base_layers.{i}.0")).collect();
        v.extend(
            [
                "sigma_layers.0",
                "base_remap_layers.0",
                "rgb_layers.0",
                "rgb_layers.2",
            ]
            .map(String::from),
        );
        v
    }
    /// Expected `(n_in, n_out)` of every layer, in order.
    pub fn layer_shapes(cfg: &ModelConfig, volume: Volume) -> Vec<(usize, usize)> {
        let w = cfg.netwidth;
        let mut v: Vec<(usize, usize)> = (0..cfg.netdepth)
            .map(|l| (cfg.base_in_dim(volume, l), w))
            .collect();
        v.push((w, 1));
        v.push((w, REMAP_WIDTH));
        v.push((REMAP_WIDTH + cfg.dir_embed_dim(), w / 2));
        v.push((w / 2, 3));
        v
    }
    pub fn zeros(cfg: &ModelConfig, volume: Volume) -> Self {
        let mut layers: Vec<Linear> = Self::layer_shapes(cfg, volume)
            .into_iter()
            .map(|(i, o)| Linear::zeros(i, o))
            .collect();
        let rgb2 = layers.pop().expect("shape list has the heads");
        let rgb0 = layers.pop().expect("shape list has the heads");
        let remap = layers.pop().expect("shape list has the heads");
        let sigma = layers.pop().expect("shape list has the heads");
        Self {
            base: layers,
            sigma,
            remap,
            rgb0,
            rgb2,
        }
    }
}

/// One cascade level: the official `NerfNet` (foreground and background `MLPNet`).
#[derive(Clone, Debug, PartialEq)]
pub struct NerfNet {
    pub fg: MlpNet,
    pub bg: MlpNet,
}

impl NerfNet {
    pub fn net(&self, volume: Volume) -> &MlpNet {
        match volume {
            Volume::Fg => &self.fg,
            Volume::Bg => &self.bg,
        }
    }

    pub fn net_mut(&mut self, volume: Volume) -> &mut MlpNet {
        match volume {
            Volume::Fg => &mut self.fg,
            Volume::Bg => &mut self.bg,
        }
    }
}

/// A whole NeRF++ model: configuration plus one [`NerfNet`] per cascade level.
#[derive(Clone, Debug, PartialEq)]
pub struct Model {
    pub config: ModelConfig,
    pub levels: Vec<NerfNet>,
    /// Free-form metadata carried through load/save (seed, provenance, ...).
    pub metadata: BTreeMap<String, String>,
}

/// The official `config` metadata entry (`cascade_samples` is a comma-separated string there).
#[derive(serde::Deserialize)]
struct OfficialConfig {
    netdepth: usize,
    netwidth: usize,
    max_freq_log2: usize,
    max_freq_log2_viewdirs: usize,
    #[serde(default)]
    cascade_level: Option<usize>,
    #[serde(default)]
    cascade_samples: Option<serde_json::Value>,
    #[serde(default)]
    skips: Option<Vec<usize>>,
    /// nerfpp's bounded scenes: `"none"` (no `bg_net` tensors), with `background_rgb`.
    #[serde(default)]
    background: Option<String>,
    #[serde(default)]
    background_rgb: Option<[f32; 3]>,
}

impl Model {
    /// All tensors of the model with their official names, in a stable order.
    pub fn named_tensors(&self) -> Vec<(String, Vec<usize>, &[f32])> {
        let mut out = Vec::new();
        for (m, level) in self.levels.iter().enumerate() {
            for &volume in self.config.volumes() {
                let net = level.net(volume);
                for (stem, layer) in MlpNet::layer_names(self.config.netdepth)
                    .iter()
                    .zip(net.layers())
                {
                    let p = format!("net_{m}.{}.{stem}", volume.net_name());
                    out.push((
                        format!("{p}.weight"),
                        vec![layer.n_out, layer.n_in],
                        &layer.weight[..],
                    ));
                    out.push((format!("{p}.bias"), vec![layer.n_out], &layer.bias[..]));
                }
            }
        }
        out
    }

    /// Replaces every tensor's values, in [`Model::named_tensors`] order (shapes unchanged;
    /// each slice must have its tensor's length).
    pub fn set_tensors(&mut self, values: &[Vec<f32>]) {
        let mut it = values.iter();
        let volumes = self.config.volumes();
        for level in &mut self.levels {
            for &volume in volumes {
                for layer in level.net_mut(volume).layers_mut() {
                    let w = it.next().expect("one value list per tensor");
                    assert_eq!(w.len(), layer.weight.len(), "weight length");
                    layer.weight.clone_from(w);
                    let b = it.next().expect("one value list per tensor");
                    assert_eq!(b.len(), layer.bias.len(), "bias length");
                    layer.bias.clone_from(b);
                }
            }
        }
    }

    /// A zero-initialised model of `config` (for tests and for initialisers to fill).
    pub fn zeros(config: ModelConfig) -> Self {
        let levels = (0..config.cascade_samples.len())
            .map(|_| NerfNet {
                fg: MlpNet::zeros(&config, Volume::Fg),
                bg: MlpNet::zeros(&config, Volume::Bg),
            })
            .collect();
        Self {
            config,
            levels,
            metadata: BTreeMap::new(),
        }
    }

    /// The numeric mode the model was trained with: metadata `numeric_mode` (`official` or
    /// `robust`); models without it (such as checkpoints of the official code) are `official`.
    pub fn numeric_mode(&self) -> crate::model::NumericMode {
        match self.metadata.get("numeric_mode").map(String::as_str) {
            Some("robust") => crate::model::NumericMode::Robust,
            _ => crate::model::NumericMode::Official,
        }
    }

    /// Total number of parameters.
    pub fn n_params(&self) -> usize {
        self.named_tensors().iter().map(|(_, _, d)| d.len()).sum()
    }

    /// Parses safetensors bytes; `path` is only used in error messages.
    pub fn from_bytes(bytes: &[u8], path: &Path) -> Result<Self, ModelError> {
        let fmt = |reason: String| ModelError::Format {
            path: path.into(),
            reason,
        };
        let (_, meta) = SafeTensors::read_metadata(bytes).map_err(|e| fmt(e.to_string()))?;
        let st = SafeTensors::deserialize(bytes).map_err(|e| fmt(e.to_string()))?;
        let metadata: BTreeMap<String, String> = meta
            .metadata()
            .clone()
            .unwrap_or_default()
            .into_iter()
            .collect();
        let mut tensors: HashMap<String, safetensors::tensor::TensorView<'_>> =
            st.tensors().into_iter().collect();

        let config = match metadata.get("config") {
            Some(text) => Self::parse_config(text, &tensors, path)?,
            None => Self::infer_config(&tensors, path)?,
        };

        let mut model = Model::zeros(config.clone());
        model.metadata = metadata;
        for m in 0..config.cascade_samples.len() {
            for &volume in config.volumes() {
                let shapes = MlpNet::layer_shapes(&config, volume);
                let names = MlpNet::layer_names(config.netdepth);
                let net = model.levels[m].net_mut(volume);
                for ((stem, (n_in, n_out)), layer) in names.iter().zip(shapes).zip(net.layers_mut())
                {
                    let p = format!("net_{m}.{}.{stem}", volume.net_name());
                    layer.weight =
                        take_f32(&mut tensors, &format!("{p}.weight"), &[n_out, n_in], path)?;
                    layer.bias = take_f32(&mut tensors, &format!("{p}.bias"), &[n_out], path)?;
                }
            }
        }
        if let Some(extra) = {
            let mut rest: Vec<&String> = tensors.keys().collect();
            rest.sort();
            rest.first().map(|s| s.to_string())
        } {
            return Err(ModelError::Unexpected {
                path: path.into(),
                tensor: extra,
            });
        }
        Ok(model)
    }

    fn parse_config(
        text: &str,
        tensors: &HashMap<String, safetensors::tensor::TensorView<'_>>,
        path: &Path,
    ) -> Result<ModelConfig, ModelError> {
        let bad = |reason: String| ModelError::Config {
            path: path.into(),
            reason,
        };
        let oc: OfficialConfig = serde_json::from_str(text).map_err(|e| bad(e.to_string()))?;
        let cascade_samples: Vec<usize> = match &oc.cascade_samples {
            None => vec![64, 128],
            Some(serde_json::Value::String(s)) => s
                .split(',')
                .map(|t| {
                    t.trim()
                        .parse::<usize>()
                        .map_err(|e| bad(format!("cascade_samples `{s}`: {e}")))
                })
                .collect::<Result<_, _>>()?,
            Some(serde_json::Value::Array(a)) => a
                .iter()
                .map(|v| {
                    v.as_u64()
                        .map(|x| x as usize)
                        .ok_or_else(|| bad(format!("cascade_samples entry {v}")))
                })
                .collect::<Result<_, _>>()?,
            Some(v) => {
                return Err(bad(format!(
                    "cascade_samples must be a string or a list, found {v}"
                )))
            }
        };
        if let Some(levels) = oc.cascade_level {
            if levels != cascade_samples.len() {
                return Err(bad(format!(
                    "cascade_level = {levels} but cascade_samples lists {} levels",
                    cascade_samples.len()
                )));
            }
        }
        let n_levels = (0..)
            .take_while(|m| tensors.contains_key(&format!("net_{m}.fg_net.base_layers.0.0.weight")))
            .count();
        if n_levels > 0 && n_levels != cascade_samples.len() {
            return Err(bad(format!(
                "config lists {} cascade levels but the file holds {n_levels}",
                cascade_samples.len()
            )));
        }
        let background = match (oc.background.as_deref(), oc.background_rgb) {
            (None | Some("nerf"), None) => Background::Nerf,
            (Some("none"), Some(c)) if c.iter().all(|v| v.is_finite()) => Background::Colour(c),
            (Some("none"), c) => {
                return Err(bad(format!(
                    "background `none` needs a finite background_rgb [r, g, b], found {c:?}"
                )))
            }
            (b, c) => {
                return Err(bad(format!(
                    "background {b:?} with background_rgb {c:?}: expected \"nerf\" (no colour) or \"none\" with a colour"
                )))
            }
        };
        let cfg = ModelConfig {
            netdepth: oc.netdepth,
            netwidth: oc.netwidth,
            max_freq_log2: oc.max_freq_log2,
            max_freq_log2_viewdirs: oc.max_freq_log2_viewdirs,
            cascade_samples,
            skips: oc.skips.unwrap_or_else(|| vec![4]),
            background,
        };
        cfg.validate().map_err(bad)?;
        Ok(cfg)
    }

    /// Infers the architecture from tensor shapes when the file has no `config` metadata.
    /// Sample counts cannot be inferred: they default to the paper's 64 + 128.
    fn infer_config(
        tensors: &HashMap<String, safetensors::tensor::TensorView<'_>>,
        path: &Path,
    ) -> Result<ModelConfig, ModelError> {
        let shape = |name: &str| -> Result<Vec<usize>, ModelError> {
            tensors
                .get(name)
                .map(|t| t.shape().to_vec())
                .ok_or_else(|| ModelError::Missing {
                    path: path.into(),
                    tensor: name.into(),
                })
        };
        let n_levels = (0..)
            .take_while(|m| tensors.contains_key(&format!("net_{m}.fg_net.base_layers.0.0.weight")))
            .count();
        if n_levels == 0 {
            return Err(ModelError::Missing {
                path: path.into(),
                tensor: "net_0.fg_net.base_layers.0.0.weight".into(),
            });
        }
        let depth = (0..)
            .take_while(|i| tensors.contains_key(&format!("net_0.fg_net.base_layers.{i}.0.weight")))
            .count();
        let bad = |reason: String| ModelError::Config {
            path: path.into(),
            reason,
        };
        // A weight is a matrix: a tensor of another rank is refused before it is indexed.
        let matrix = |name: &str| -> Result<(usize, usize), ModelError> {
            match shape(name)?.as_slice() {
                &[rows, cols] => Ok((rows, cols)),
                s => Err(bad(format!("`{name}` has shape {s:?}, expected a matrix"))),
            }
        };
        let (width, pos_dim) = matrix("net_0.fg_net.base_layers.0.0.weight")?;
        let rgb0 = [0, matrix("net_0.fg_net.rgb_layers.0.weight")?.1];
        if pos_dim % 3 != 0 || (pos_dim / 3) % 2 != 1 {
            return Err(bad(format!(
                "cannot infer position frequencies from input width {pos_dim}"
            )));
        }
        let dir_dim = rgb0[1]
            .checked_sub(REMAP_WIDTH)
            .ok_or_else(|| bad(format!("rgb_layers.0 input width {} < 256", rgb0[1])))?;
        if dir_dim % 3 != 0 || (dir_dim / 3) % 2 != 1 {
            return Err(bad(format!(
                "cannot infer view-direction frequencies from width {dir_dim}"
            )));
        }
        let skips = (1..depth)
            .filter(|i| {
                matrix(&format!("net_0.fg_net.base_layers.{i}.0.weight"))
                    .map(|(_, cols)| cols == width + pos_dim)
                    .unwrap_or(false)
            })
            .map(|i| i - 1)
            .collect::<Vec<_>>();
        let defaults = [64usize, 128, 128, 128];
        // Without a background net the file is a bounded scene; its colour is not in it.
        let background = if tensors.contains_key("net_0.bg_net.base_layers.0.0.weight") {
            Background::Nerf
        } else {
            Background::Colour([1.0; 3])
        };
        let cfg = ModelConfig {
            netdepth: depth,
            netwidth: width,
            max_freq_log2: (pos_dim / 3 - 1) / 2,
            max_freq_log2_viewdirs: (dir_dim / 3 - 1) / 2,
            cascade_samples: defaults.iter().copied().take(n_levels).collect(),
            skips: if skips.is_empty() { vec![4] } else { skips },
            background,
        };
        log::warn!(
            "{}: no `config` metadata; inferred {cfg:?} (sample counts are the paper's defaults)",
            path.display()
        );
        cfg.validate().map_err(bad)?;
        Ok(cfg)
    }

    /// Writes the model as safetensors with the config in the metadata, atomically (temp + rename).
    pub fn save(&self, path: &Path) -> Result<(), ModelError> {
        let io = |cause| ModelError::Io {
            path: path.into(),
            cause,
        };
        let tensors = self.named_tensors();
        let views: Vec<(String, safetensors::tensor::TensorView<'_>)> = tensors
            .iter()
            .map(|(name, shape, data)| {
                let bytes: &[u8] = bytemuck::cast_slice(data);
                let view = safetensors::tensor::TensorView::new(Dtype::F32, shape.clone(), bytes)
                    .expect("shape matches data length by construction");
                (name.clone(), view)
            })
            .collect();
        let mut meta: HashMap<String, String> = self.metadata.clone().into_iter().collect();
        let c = &self.config;
        let mut config = serde_json::json!({
            "netdepth": c.netdepth, "netwidth": c.netwidth, "max_freq_log2": c.max_freq_log2,
            "max_freq_log2_viewdirs": c.max_freq_log2_viewdirs, "use_viewdirs": true,
            "cascade_level": c.cascade_samples.len(),
            "cascade_samples": c.cascade_samples.iter().map(|s| s.to_string()).collect::<Vec<_>>().join(","),
            "skips": c.skips,
        });
        if let Some(rgb) = c.background.colour() {
            config["background"] = "none".into();
            config["background_rgb"] = serde_json::json!(rgb);
        }
        meta.insert("config".into(), config.to_string());
        let bytes = safetensors::serialize(views, Some(meta)).map_err(|e| ModelError::Format {
            path: path.into(),
            reason: e.to_string(),
        })?;
        crate::io::write_atomic(path, &bytes).map_err(io)
    }
}

fn take_f32(
    tensors: &mut HashMap<String, safetensors::tensor::TensorView<'_>>,
    name: &str,
    expected: &[usize],
    path: &Path,
) -> Result<Vec<f32>, ModelError> {
    let t = tensors.remove(name).ok_or_else(|| ModelError::Missing {
        path: path.into(),
        tensor: name.into(),
    })?;
    if t.dtype() != Dtype::F32 {
        return Err(ModelError::Dtype {
            path: path.into(),
            tensor: name.into(),
            found: format!("{:?}", t.dtype()),
        });
    }
    if t.shape() != expected {
        return Err(ModelError::Shape {
            path: path.into(),
            tensor: name.into(),
            found: t.shape().to_vec(),
            expected: expected.to_vec(),
        });
    }
    let data: Vec<f32> = t
        .data()
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect();
    if let Some((index, &value)) = data.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(ModelError::NonFinite {
            path: path.into(),
            tensor: name.into(),
            index,
            value,
        });
    }
    Ok(data)
}
