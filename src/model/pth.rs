//! Checkpoints of the official NeRF++ code (`model_NNNNNN.pth`, `torch.save` of a dict of
//! `net_{m}` / `optim_{m}` state dicts), read natively with the `pytorch-reader` crate: the zip
//! container of torch ≥ 1.6 and the legacy pickle stream before it. Nothing in the file is
//! executed: the reader interprets the pickle's tensor records only, sizes are checked against
//! the file before anything is allocated, and any entry that is not part of a NeRF++ checkpoint
//! is an error naming it.
//!
//! Names: `net_{m}.module.nerf_net.X` (the DDP prefix; `net_{m}.nerf_net.X` without DDP) is the
//! model's `net_{m}.X`; `net_{m}.module.autoexpo_params.NAME` (per-image exposure, which does
//! not enter rendering) goes to the metadata `autoexpo_params`; `optim_{m}.state.I.{exp_avg,
//! exp_avg_sq, step}` is the level's Adam state, parameter I in `net.parameters()` order (the
//! model's tensor order, then the autoexposure parameters).
//!
//! The architecture comes from the official `args.txt` (beside the checkpoint, or given), or
//! is inferred from the tensor shapes, the sample counts then being defaults (a warning says so).

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use super::weights::{Model, ModelError};

/// The most bytes a checkpoint may have (a bound on what an untrusted file can make us read).
pub const MAX_PTH_BYTES: u64 = 8 << 30;

/// The official `args.txt`: `key = value` per line.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct OfficialArgs {
    pub values: BTreeMap<String, String>,
    pub path: PathBuf,
}

impl OfficialArgs {
    pub fn read(path: &Path) -> Result<Self, ModelError> {
        let meta = std::fs::metadata(path).map_err(|cause| ModelError::Io {
            path: path.into(),
            cause,
        })?;
        if meta.len() > 1 << 20 {
            return Err(config_err(
                path,
                format!("{} bytes: not an args.txt", meta.len()),
            ));
        }
        let text = crate::io::bounded::read_text(path).map_err(|cause| ModelError::Io {
            path: path.into(),
            cause,
        })?;
        let mut values = BTreeMap::new();
        for (i, line) in text.lines().enumerate() {
            let line = line.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let (k, v) = line.split_once('=').ok_or_else(|| {
                config_err(path, format!("line {}: expected `key = value`", i + 1))
            })?;
            values.insert(k.trim().to_string(), v.trim().to_string());
        }
        Ok(Self {
            values,
            path: path.into(),
        })
    }

    pub fn get(&self, key: &str) -> Option<&str> {
        self.values.get(key).map(String::as_str)
    }

    /// A numeric value; missing → `None`, malformed → an error naming the key.
    pub fn num<T: std::str::FromStr>(&self, key: &str) -> Result<Option<T>, ModelError> {
        match self.get(key) {
            None => Ok(None),
            Some(v) => v
                .parse::<T>()
                .map(Some)
                .map_err(|_| config_err(&self.path, format!("`{key} = {v}` is not a number"))),
        }
    }

    /// The `config` metadata entry of a nerfpp model file for this architecture.
    fn model_config_json(&self) -> Result<String, ModelError> {
        let need = |k: &str| -> Result<usize, ModelError> {
            self.num::<usize>(k)?
                .ok_or_else(|| config_err(&self.path, format!("`{k}` missing")))
        };
        if let Some(v) = self.get("use_viewdirs") {
            if !v.eq_ignore_ascii_case("true") {
                return Err(config_err(
                    &self.path,
                    format!("use_viewdirs = {v}: only models with view directions are supported"),
                ));
            }
        }
        let samples = self
            .get("cascade_samples")
            .ok_or_else(|| config_err(&self.path, "`cascade_samples` missing".into()))?;
        Ok(serde_json::json!({
            "netdepth": need("netdepth")?,
            "netwidth": need("netwidth")?,
            "max_freq_log2": need("max_freq_log2")?,
            "max_freq_log2_viewdirs": need("max_freq_log2_viewdirs")?,
            "cascade_samples": samples,
            "cascade_level": self.num::<usize>("cascade_level")?,
            "use_viewdirs": true,
        })
        .to_string())
    }
}

fn config_err(path: &Path, reason: String) -> ModelError {
    ModelError::Config {
        path: path.into(),
        reason,
    }
}

fn format_err(path: &Path, reason: impl Into<String>) -> ModelError {
    ModelError::Checkpoint {
        path: path.into(),
        reason: reason.into(),
    }
}

/// A tensor's shape and values.
type Shaped = (Vec<usize>, Vec<f32>);
/// One parameter's Adam state as the file has it: (exp_avg, exp_avg_sq, step), keyed by
/// (level, parameter index).
type Slot = (Option<Shaped>, Option<Shaped>, Option<f64>);

/// One level's Adam state in the model's layout: the moments as models (same tensors, same
/// order), and the step count.
#[derive(Clone, Debug)]
pub struct OfficialAdam {
    pub step: u64,
    pub exp_avg: Model,
    pub exp_avg_sq: Model,
}

/// What an official checkpoint holds.
#[derive(Clone, Debug)]
pub struct OfficialCheckpoint {
    pub model: Model,
    /// The Adam state (every level at the same step), where the file has one.
    pub adam: Option<OfficialAdam>,
    /// The `args.txt` the architecture came from.
    pub args: Option<OfficialArgs>,
    /// What was assumed (inferred architecture).
    pub warnings: Vec<String>,
}

/// Whether `bytes` (the start of a file) look like a safetensors file rather than a checkpoint
/// of torch: safetensors begins with an 8-byte header length and `{`.
pub fn looks_like_safetensors(head: &[u8]) -> bool {
    head.len() >= 9 && head[8] == b'{'
}

/// Reads an official checkpoint. `args`: the `args.txt` to take the architecture from; `None`
/// looks for one beside the checkpoint and infers from the shapes without it.
pub fn read(path: &Path, args: Option<&Path>) -> Result<OfficialCheckpoint, ModelError> {
    read_as(path, path, args)
}

/// The length of the checkpoint at `open` (named `path`): a regular file (a FIFO or a device is
/// refused here, never handed to the reader) of at most [`MAX_PTH_BYTES`].
fn checkpoint_len(open: &Path, path: &Path) -> Result<u64, ModelError> {
    let (_, len) = crate::io::bounded::open_regular(open).map_err(|cause| ModelError::Io {
        path: path.into(),
        cause,
    })?;
    if len > MAX_PTH_BYTES {
        return Err(format_err(
            path,
            format!("{len} bytes: larger than any NeRF++ checkpoint"),
        ));
    }
    Ok(len)
}

/// [`read`] of the file opened at `open` (an open file's own name, `/proc/self/fd/N`), named
/// `path` in errors and looked for `args.txt` beside.
pub(crate) fn read_as(
    open: &Path,
    path: &Path,
    args: Option<&Path>,
) -> Result<OfficialCheckpoint, ModelError> {
    let len = checkpoint_len(open, path)?;
    let mut warnings = Vec::new();
    let args = match args {
        Some(a) => Some(OfficialArgs::read(a)?),
        None => {
            let beside = path.with_file_name("args.txt");
            if beside.is_file() {
                Some(OfficialArgs::read(&beside)?)
            } else {
                None
            }
        }
    };
    let reader = pytorch_reader::PytorchReader::new(open)
        .map_err(|e| format_err(path, format!("not a readable PyTorch checkpoint: {e}")))?;
    let tensors = reader.tensors();
    if tensors.is_empty() {
        return Err(format_err(
            path,
            "holds no tensors: not a NeRF++ checkpoint",
        ));
    }
    // Nothing is materialised beyond what the file holds (see check_reach).
    check_reach(path, tensors.iter(), len)?;
    let read_f32 = |name: &str, t: &pytorch_reader::Tensor| read_f32(path, name, t);
    // Sort the entries: nets, autoexposure, optimizer state; anything else is refused.
    let mut net: BTreeMap<String, (Vec<usize>, Vec<f32>)> = BTreeMap::new();
    let mut autoexpo: BTreeMap<String, BTreeMap<String, Vec<f32>>> = BTreeMap::new();
    let mut optim: BTreeMap<(usize, usize), Slot> = BTreeMap::new();
    let mut names: Vec<&String> = tensors.keys().collect();
    names.sort();
    for name in names {
        let t = &tensors[name];
        let unexpected = || {
            format_err(
                path,
                format!("unexpected entry `{name}`: not part of a NeRF++ checkpoint (net_M / optim_M state dicts)"),
            )
        };
        let (head, rest) = name.split_once('.').ok_or_else(unexpected)?;
        if let Some(m) = head
            .strip_prefix("net_")
            .and_then(|m| m.parse::<usize>().ok())
        {
            let rest = rest.strip_prefix("module.").unwrap_or(rest);
            if let Some(inner) = rest.strip_prefix("nerf_net.") {
                net.insert(
                    format!("net_{m}.{inner}"),
                    (t.shape().to_vec(), read_f32(name, t)?),
                );
            } else if let Some(img) = rest.strip_prefix("autoexpo_params.") {
                autoexpo
                    .entry(format!("net_{m}"))
                    .or_default()
                    .insert(img.to_string(), read_f32(name, t)?);
            } else {
                return Err(unexpected());
            }
        } else if let Some(m) = head
            .strip_prefix("optim_")
            .and_then(|m| m.parse::<usize>().ok())
        {
            let mut parts = rest.splitn(3, '.');
            let (Some("state"), Some(i), Some(field)) = (parts.next(), parts.next(), parts.next())
            else {
                return Err(unexpected());
            };
            let i: usize = i.parse().map_err(|_| unexpected())?;
            let slot = optim.entry((m, i)).or_default();
            match field {
                "exp_avg" => slot.0 = Some((t.shape().to_vec(), read_f32(name, t)?)),
                "exp_avg_sq" => slot.1 = Some((t.shape().to_vec(), read_f32(name, t)?)),
                "step" => {
                    let v = read_f32(name, t)?;
                    if v.len() != 1 {
                        return Err(format_err(path, format!("`{name}`: a step is one number")));
                    }
                    slot.2 = Some(v[0] as f64);
                }
                _ => return Err(unexpected()),
            }
        } else {
            return Err(unexpected());
        }
    }
    if net.is_empty() {
        return Err(format_err(
            path,
            "no `net_0` nerf_net state dict: not a NeRF++ checkpoint",
        ));
    }
    // The model through the safetensors reader: one place checks names, shapes and values.
    let meta = metadata(path, args.as_ref(), &autoexpo, &mut warnings)?;
    let model = model_from(&net, &meta, path)?;
    let adam = adam_state(&model, &optim, path)?;
    Ok(OfficialCheckpoint {
        model,
        adam,
        args,
        warnings,
    })
}

/// Nothing is materialised beyond what the file holds. A view can declare more elements than
/// its storage has (`expand` gives stride 0; `as_strided` overlaps), so the reader's own check
/// (the view's reach within its storage) bounds nothing: the tensors' bytes must add up to at
/// most the file's `len`. A NeRF++ checkpoint stores every parameter and moment in a storage of
/// its own, so a real one always passes; a view that repeats its storage beyond that is
/// refused here, before any tensor is read.
fn check_reach<'t>(
    path: &Path,
    tensors: impl Iterator<Item = (&'t String, &'t pytorch_reader::Tensor)>,
    len: u64,
) -> Result<(), ModelError> {
    let mut sorted: Vec<(&String, &pytorch_reader::Tensor)> = tensors.collect();
    sorted.sort_by(|a, b| a.0.cmp(b.0));
    let mut total: u64 = 0;
    for (name, t) in sorted {
        let bytes = (t.num_elements() as u64).saturating_mul(t.dtype().size() as u64);
        total = total.saturating_add(bytes);
        if bytes > len || total > len {
            return Err(format_err(
                path,
                format!(
                    "`{name}` ({:?}, {bytes} bytes) takes the tensors past the file's {len} bytes: a view larger than its storage (an expanded or overlapping tensor) is not a NeRF++ checkpoint",
                    t.shape()
                ),
            ));
        }
    }
    Ok(())
}

/// A float32 tensor's values (any other dtype is refused).
fn read_f32(path: &Path, name: &str, t: &pytorch_reader::Tensor) -> Result<Vec<f32>, ModelError> {
    if !matches!(t.dtype(), pytorch_reader::DType::F32) {
        return Err(format_err(
            path,
            format!("`{name}` is {:?}, expected float32", t.dtype()),
        ));
    }
    let bytes = t
        .read()
        .map_err(|e| format_err(path, format!("`{name}`: {e}")))?;
    if bytes.len() != t.num_elements() * 4 {
        return Err(format_err(
            path,
            format!(
                "`{name}`: {} bytes for {} elements",
                bytes.len(),
                t.num_elements()
            ),
        ));
    }
    Ok(bytemuck::pod_collect_to_vec(&bytes))
}

/// The safetensors metadata of the model read from `path`: its config from `args` (else a
/// warning that it is inferred), the numeric mode, the source, the step, autoexposure.
fn metadata(
    path: &Path,
    args: Option<&OfficialArgs>,
    autoexpo: &BTreeMap<String, BTreeMap<String, Vec<f32>>>,
    warnings: &mut Vec<String>,
) -> Result<HashMap<String, String>, ModelError> {
    let mut meta: HashMap<String, String> = HashMap::new();
    match args {
        Some(a) => {
            meta.insert("config".into(), a.model_config_json()?);
        }
        None => warnings.push(format!(
            "{}: no args.txt beside it and none given: the architecture is inferred from the tensor shapes and the sample counts are defaults",
            path.display()
        )),
    }
    meta.insert("numeric_mode".into(), "official".into());
    meta.insert(
        "source".into(),
        format!("official NeRF++ checkpoint {}", path.display()),
    );
    if let Some(step) = step_of(path) {
        meta.insert("step".into(), step.to_string());
    }
    if !autoexpo.is_empty() {
        meta.insert(
            "autoexpo_params".into(),
            serde_json::to_string(autoexpo).expect("autoexposure serialises"),
        );
    }
    Ok(meta)
}

/// The step in an official checkpoint's name (`model_009772.pth` → 9772).
fn step_of(path: &Path) -> Option<u64> {
    let stem = path.file_stem()?.to_string_lossy().into_owned();
    let digits = stem.strip_prefix("model_")?;
    let digits: String = digits.chars().take_while(char::is_ascii_digit).collect();
    digits.parse().ok()
}

fn model_from(
    tensors: &BTreeMap<String, (Vec<usize>, Vec<f32>)>,
    meta: &HashMap<String, String>,
    path: &Path,
) -> Result<Model, ModelError> {
    let views: Vec<(String, safetensors::tensor::TensorView<'_>)> = tensors
        .iter()
        .map(|(n, (shape, data))| {
            safetensors::tensor::TensorView::new(
                safetensors::Dtype::F32,
                shape.clone(),
                bytemuck::cast_slice(data),
            )
            .map(|v| (n.clone(), v))
            .map_err(|e| format_err(path, format!("`{n}`: {e}")))
        })
        .collect::<Result<_, _>>()?;
    let bytes = safetensors::serialize(views, Some(meta.clone()))
        .map_err(|e| format_err(path, e.to_string()))?;
    Model::from_bytes(&bytes, path)
}

/// The Adam moments of every level in the model's tensor order (the first parameters of each
/// level's optimizer; the autoexposure parameters after them are dropped).
fn adam_state(
    model: &Model,
    optim: &BTreeMap<(usize, usize), Slot>,
    path: &Path,
) -> Result<Option<OfficialAdam>, ModelError> {
    if optim.is_empty() {
        return Ok(None);
    }
    let (mut m_model, mut v_model) = (model.clone(), model.clone());
    let mut step: Option<f64> = None;
    let levels = model.levels.len();
    let names: Vec<(String, Vec<usize>)> = model
        .named_tensors()
        .into_iter()
        .map(|(n, s, _)| (n, s))
        .collect();
    let mut exp_avg: Vec<Vec<f32>> = Vec::with_capacity(names.len());
    let mut exp_avg_sq: Vec<Vec<f32>> = Vec::with_capacity(names.len());
    for m in 0..levels {
        let prefix = format!("net_{m}.");
        for (i, (name, shape)) in names
            .iter()
            .filter(|(n, _)| n.starts_with(&prefix))
            .enumerate()
        {
            let slot = optim.get(&(m, i)).ok_or_else(|| {
                format_err(
                    path,
                    format!("optim_{m} has no state for parameter {i} (`{name}`)"),
                )
            })?;
            let (Some((sa, a)), Some((sb, b)), Some(s)) = (&slot.0, &slot.1, slot.2) else {
                return Err(format_err(
                    path,
                    format!("optim_{m}.state.{i} lacks exp_avg, exp_avg_sq or step"),
                ));
            };
            if sa != shape || sb != shape {
                return Err(format_err(
                    path,
                    format!(
                        "optim_{m}.state.{i} has shape {sa:?}, its parameter `{name}` {shape:?}"
                    ),
                ));
            }
            match step {
                None => step = Some(s),
                Some(t) if t != s => {
                    return Err(format_err(
                        path,
                        format!("the optimizers are at different steps ({t} and {s})"),
                    ))
                }
                _ => {}
            }
            exp_avg.push(a.clone());
            exp_avg_sq.push(b.clone());
        }
    }
    let step = step.unwrap_or(0.0);
    if !(step.is_finite() && step >= 0.0 && step.fract() == 0.0 && step < u32::MAX as f64) {
        return Err(format_err(
            path,
            format!("Adam step {step} is not a step count"),
        ));
    }
    m_model.set_tensors(&exp_avg);
    v_model.set_tensors(&exp_avg_sq);
    Ok(Some(OfficialAdam {
        step: step as u64,
        exp_avg: m_model,
        exp_avg_sq: v_model,
    }))
}
