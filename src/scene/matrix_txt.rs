//! NeRF++ `pose/*.txt` and `intrinsics/*.txt`: 16 numbers, a row-major 4x4 matrix, any
//! whitespace. Errors name the file and the line of the offending token.

use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum MatrixError {
    #[error("{path}: cannot read: {cause}")]
    Io {
        path: PathBuf,
        cause: std::io::Error,
    },
    #[error("{path}:{line}: `{token}` is not a number")]
    NotANumber {
        path: PathBuf,
        line: usize,
        token: String,
    },
    #[error("{path}:{line}: value {value} is not finite")]
    NonFinite {
        path: PathBuf,
        line: usize,
        value: f64,
    },
    #[error("{path}: expected 16 numbers (a 4x4 matrix), found {found}")]
    Count { path: PathBuf, found: usize },
    #[error("{path}: {reason}")]
    Invalid { path: PathBuf, reason: String },
}

/// Parses a 4x4 row-major matrix from text; `path` names the source in errors.
pub fn parse(text: &str, path: &Path) -> Result<[[f64; 4]; 4], MatrixError> {
    let mut vals = Vec::with_capacity(16);
    for (lineno, line) in text.lines().enumerate() {
        for token in line
            .split(|c: char| c.is_whitespace() || c == ',')
            .filter(|t| !t.is_empty())
        {
            let v: f64 = token.parse().map_err(|_| MatrixError::NotANumber {
                path: path.into(),
                line: lineno + 1,
                token: token.into(),
            })?;
            if !v.is_finite() {
                return Err(MatrixError::NonFinite {
                    path: path.into(),
                    line: lineno + 1,
                    value: v,
                });
            }
            vals.push(v);
        }
    }
    if vals.len() != 16 {
        return Err(MatrixError::Count {
            path: path.into(),
            found: vals.len(),
        });
    }
    let mut m = [[0.0; 4]; 4];
    for (i, v) in vals.into_iter().enumerate() {
        m[i / 4][i % 4] = v;
    }
    Ok(m)
}

pub fn load(path: &Path) -> Result<[[f64; 4]; 4], MatrixError> {
    let text = crate::io::bounded::read_text(path).map_err(|cause| MatrixError::Io {
        path: path.into(),
        cause,
    })?;
    parse(&text, path)
}

/// Checks that the upper 3x3 of a camera-to-world matrix is a rotation (orthonormal, det +1,
/// within 1e-4) and the last row is `0 0 0 1`.
pub fn check_pose(m: &[[f64; 4]; 4], path: &Path) -> Result<(), MatrixError> {
    let bad = |reason: String| {
        Err(MatrixError::Invalid {
            path: path.into(),
            reason,
        })
    };
    if m[3] != [0.0, 0.0, 0.0, 1.0] {
        return bad(format!("last row must be `0 0 0 1`, found {:?}", m[3]));
    }
    // Rᵀ·R = I (orthonormal columns) and det R = +1 (not a reflection).
    let r = crate::scene::geometry::rotation(m);
    let gram = r.transpose() * r;
    for i in 0..3 {
        for j in 0..3 {
            let got = gram.col(j)[i];
            let want = if i == j { 1.0 } else { 0.0 };
            if !((got - want).abs() <= 1e-4) {
                return bad(format!(
                    "the 3x3 block is not a rotation (column {i}·column {j} = {got:.6})"
                ));
            }
        }
    }
    let det = r.determinant();
    if !(det > 0.0) {
        return bad(format!(
            "the 3x3 block is a reflection (determinant {det:.6})"
        ));
    }
    Ok(())
}

/// Checks a pinhole intrinsics matrix: positive focal lengths, `K[2] = 0 0 1`.
pub fn check_intrinsics(k: &[[f64; 4]; 4], path: &Path) -> Result<(), MatrixError> {
    if !(k[0][0] > 0.0 && k[1][1] > 0.0)
        || k[1][0] != 0.0
        || k[2][0] != 0.0
        || k[2][1] != 0.0
        || k[2][2] != 1.0
    {
        return Err(MatrixError::Invalid {
            path: path.into(),
            reason: format!("not a pinhole intrinsics matrix [[fx, s, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0: {:?}", &k[..3]),
        });
    }
    Ok(())
}
