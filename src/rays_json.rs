//! The `render-rays` input format: `{"ray_o": [[x,y,z],…], "ray_d": [[x,y,z],…],
//! "min_depth": 1e-4 | [..]}` (min_depth optional, default 1e-4). See docs/USAGE.md, "Formats and conventions".

use std::path::{Path, PathBuf};

use serde_json::Value;

use crate::rays::Rays;

/// Default near bound of the official sampler (`RaySamplerSingleImage.get_all`).
pub const DEFAULT_MIN_DEPTH: f32 = 1e-4;

#[derive(Debug, thiserror::Error)]
pub enum RaysJsonError {
    #[error("{path}: cannot read: {cause}")]
    Io {
        path: PathBuf,
        cause: std::io::Error,
    },
    #[error("{path}: not JSON: {cause}")]
    Json {
        path: PathBuf,
        cause: serde_json::Error,
    },
    #[error("{path}: {key}: {reason}")]
    Field {
        path: PathBuf,
        key: String,
        reason: String,
    },
}

fn vec3_list(v: &Value, path: &Path, key: &str) -> Result<Vec<[f32; 3]>, RaysJsonError> {
    let err = |reason: String| RaysJsonError::Field {
        path: path.into(),
        key: key.into(),
        reason,
    };
    let list = v
        .get(key)
        .ok_or_else(|| err("missing".into()))?
        .as_array()
        .ok_or_else(|| err("must be a list of 3-vectors".into()))?;
    list.iter()
        .enumerate()
        .map(|(i, item)| {
            let a = item
                .as_array()
                .filter(|a| a.len() == 3)
                .ok_or_else(|| err(format!("entry {i} is not a 3-vector")))?;
            let mut out = [0f32; 3];
            for (j, x) in a.iter().enumerate() {
                let f = x
                    .as_f64()
                    .ok_or_else(|| err(format!("entry {i}[{j}] is not a number")))?;
                if !f.is_finite() {
                    return Err(err(format!("entry {i}[{j}] is not finite")));
                }
                out[j] = f as f32;
            }
            Ok(out)
        })
        .collect()
}

/// Parses rays from JSON text; `path` names the source in errors.
pub fn parse(text: &str, path: &Path) -> Result<Rays, RaysJsonError> {
    let v: Value = serde_json::from_str(text).map_err(|cause| RaysJsonError::Json {
        path: path.into(),
        cause,
    })?;
    let origin = vec3_list(&v, path, "ray_o")?;
    let dir = vec3_list(&v, path, "ray_d")?;
    let err = |key: &str, reason: String| RaysJsonError::Field {
        path: path.into(),
        key: key.into(),
        reason,
    };
    if origin.len() != dir.len() {
        return Err(err(
            "ray_d",
            format!("{} directions for {} origins", dir.len(), origin.len()),
        ));
    }
    if let Some(i) = dir.iter().position(|d| d.iter().all(|x| *x == 0.0)) {
        return Err(err("ray_d", format!("entry {i} is the zero vector")));
    }
    let min_depth = match v.get("min_depth") {
        None | Some(Value::Null) => vec![DEFAULT_MIN_DEPTH; origin.len()],
        Some(Value::Number(n)) => vec![n.as_f64().unwrap_or(f64::NAN) as f32; origin.len()],
        Some(Value::Array(a)) => {
            if a.len() != origin.len() {
                return Err(err(
                    "min_depth",
                    format!("{} values for {} rays", a.len(), origin.len()),
                ));
            }
            a.iter()
                .enumerate()
                .map(|(i, x)| {
                    x.as_f64()
                        .map(|f| f as f32)
                        .ok_or_else(|| err("min_depth", format!("entry {i} is not a number")))
                })
                .collect::<Result<_, _>>()?
        }
        Some(_) => {
            return Err(err(
                "min_depth",
                "must be a number or a list of numbers".into(),
            ))
        }
    };
    if let Some(i) = min_depth.iter().position(|m| !m.is_finite() || *m < 0.0) {
        return Err(err(
            "min_depth",
            format!("entry {i} must be finite and ≥ 0"),
        ));
    }
    Ok(Rays {
        origin,
        dir,
        min_depth,
    })
}

pub fn load(path: &Path) -> Result<Rays, RaysJsonError> {
    let text = crate::io::bounded::read_text(path).map_err(|cause| RaysJsonError::Io {
        path: path.into(),
        cause,
    })?;
    parse(&text, path)
}
