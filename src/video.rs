//! H.264 video of rendered frames through the `ffmpeg` program (Debian/Ubuntu package
//! `ffmpeg`; `NERFPP_FFMPEG` names another binary). Frames are streamed: each PNG is decoded
//! and piped to ffmpeg as raw RGB, so memory holds one frame whatever the path's length. The
//! video is written to a temporary file and renamed into place.

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

#[derive(Debug, thiserror::Error)]
pub enum VideoError {
    #[error("`{0}` not found: video output needs the ffmpeg program (Debian/Ubuntu: apt-get install ffmpeg)")]
    NoFfmpeg(String),
    #[error("{0}: frames per second must be a number in (0, 1000]")]
    Fps(f64),
    #[error("{0}: no frames (NAME.png) to make a video of")]
    NoFrames(PathBuf),
    #[error("{path}: {reason}")]
    Frame { path: PathBuf, reason: String },
    #[error("ffmpeg failed ({status}) writing {out}: {stderr}")]
    Ffmpeg {
        out: PathBuf,
        status: String,
        stderr: String,
    },
    #[error("{path}: {cause}")]
    Io {
        path: PathBuf,
        cause: std::io::Error,
    },
}

/// Checks a frame rate: a number in (0, 1000].
pub fn check_fps(fps: f64) -> Result<(), VideoError> {
    if fps.is_finite() && fps > 0.0 && fps <= 1000.0 {
        Ok(())
    } else {
        Err(VideoError::Fps(fps))
    }
}

/// The colour frames of a render folder in order: `NAME.png`, leaving out the `NAME_fg.png` /
/// `NAME_bg.png` outputs and hidden (temporary) files.
pub fn rgb_frames(dir: &Path) -> Result<Vec<PathBuf>, VideoError> {
    let entries = std::fs::read_dir(dir).map_err(|cause| VideoError::Io {
        path: dir.into(),
        cause,
    })?;
    let mut frames: Vec<PathBuf> = entries
        .flatten()
        .map(|e| e.path())
        .filter(|p| {
            let name = p
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default();
            name.ends_with(".png")
                && !name.starts_with('.')
                && !name.ends_with("_fg.png")
                && !name.ends_with("_bg.png")
                && p.is_file()
        })
        .collect();
    frames.sort_by(|a, b| natural_cmp(&a.to_string_lossy(), &b.to_string_lossy()));
    Ok(frames)
}

/// Natural order: runs of digits compare as numbers (`r_2` before `r_10`), the rest as text;
/// equal numbers with more leading zeros come after, so the order is total.
pub fn natural_cmp(a: &str, b: &str) -> std::cmp::Ordering {
    use std::cmp::Ordering;
    let (mut x, mut y) = (a.as_bytes(), b.as_bytes());
    loop {
        match (x.first(), y.first()) {
            (None, None) => return Ordering::Equal,
            (None, _) => return Ordering::Less,
            (_, None) => return Ordering::Greater,
            (Some(p), Some(q)) if p.is_ascii_digit() && q.is_ascii_digit() => {
                let run = |s: &[u8]| s.iter().take_while(|c| c.is_ascii_digit()).count();
                let (n, m) = (run(x), run(y));
                let (dx, dy) = (&x[..n], &y[..m]);
                let zx = dx.iter().take_while(|&&c| c == b'0').count();
                let zy = dy.iter().take_while(|&&c| c == b'0').count();
                let (vx, vy) = (&dx[zx..], &dy[zy..]);
                let ord = vx
                    .len()
                    .cmp(&vy.len())
                    .then_with(|| vx.cmp(vy))
                    .then_with(|| zx.cmp(&zy));
                if ord != Ordering::Equal {
                    return ord;
                }
                (x, y) = (&x[n..], &y[m..]);
            }
            (Some(p), Some(q)) => {
                if p != q {
                    return p.cmp(q);
                }
                (x, y) = (&x[1..], &y[1..]);
            }
        }
    }
}

fn decode(path: &Path) -> Result<image::RgbImage, VideoError> {
    image::ImageReader::open(path)
        .and_then(|r| r.with_guessed_format())
        .map_err(|cause| VideoError::Io {
            path: path.into(),
            cause,
        })?
        .decode()
        .map(|i| i.to_rgb8())
        .map_err(|e| VideoError::Frame {
            path: path.into(),
            reason: format!("cannot decode: {e}"),
        })
}

/// Encodes `frames` (PNGs of one size, in order) as an H.264 MP4 at `out`, `fps` frames per
/// second, with the ffmpeg executable `program` (a name on the PATH or a path); returns the
/// frame count and size.
pub fn encode(
    frames: &[PathBuf],
    out: &Path,
    fps: f64,
    program: &str,
) -> Result<(usize, u32, u32), VideoError> {
    check_fps(fps)?;
    let first = frames
        .first()
        .ok_or_else(|| VideoError::NoFrames(out.parent().unwrap_or(Path::new(".")).into()))?;
    let (w, h) = decode(first)?.dimensions();
    let tmp = crate::io::temp_name(out);
    let mut child = Command::new(program)
        .args(["-hide_banner", "-loglevel", "error", "-nostdin", "-y"])
        .args([
            "-f",
            "rawvideo",
            "-pix_fmt",
            "rgb24",
            "-s",
            &format!("{w}x{h}"),
        ])
        .args(["-framerate", &format!("{fps}"), "-i", "-"])
        // H.264 in yuv420p needs even sizes: pad by one pixel where odd.
        .args(["-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2"])
        .args([
            "-c:v",
            "libx264",
            "-pix_fmt",
            "yuv420p",
            "-movflags",
            "+faststart",
        ])
        .args(["-f", "mp4"])
        .arg(&tmp)
        .stdin(Stdio::piped())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|e| match e.kind() {
            std::io::ErrorKind::NotFound => VideoError::NoFfmpeg(program.to_string()),
            _ => VideoError::Io {
                path: program.into(),
                cause: e,
            },
        })?;
    // stderr is drained on a thread so that a chatty ffmpeg cannot block on a full pipe.
    let mut err_pipe = child.stderr.take().expect("piped");
    let err_reader = std::thread::spawn(move || {
        let mut s = String::new();
        use std::io::Read as _;
        let _ = err_pipe.read_to_string(&mut s);
        s
    });
    let fed = (|| -> Result<(), VideoError> {
        let mut stdin = child.stdin.take().expect("piped");
        for f in frames {
            let img = decode(f)?;
            if img.dimensions() != (w, h) {
                return Err(VideoError::Frame {
                    path: f.clone(),
                    reason: format!(
                        "is {}x{}, the first frame {w}x{h}: a video has one size",
                        img.width(),
                        img.height()
                    ),
                });
            }
            if stdin.write_all(img.as_raw()).is_err() {
                break; // ffmpeg stopped: its status and message are reported below
            }
        }
        Ok(())
    })();
    if fed.is_err() {
        let _ = child.kill();
    }
    let status = child.wait().map_err(|cause| VideoError::Io {
        path: program.into(),
        cause,
    })?;
    let stderr = err_reader.join().unwrap_or_default();
    let done = fed.and_then(|()| {
        if !status.success() {
            return Err(VideoError::Ffmpeg {
                out: out.into(),
                status: status.to_string(),
                stderr: stderr.trim().to_string(),
            });
        }
        crate::io::commit(&tmp, out).map_err(|cause| VideoError::Io {
            path: out.into(),
            cause,
        })
    });
    if done.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    done.map(|()| (frames.len(), w, h))
}

#[cfg(test)]
mod tests {
    use super::natural_cmp;

    #[test]
    fn frames_sort_in_natural_order() {
        let mut v = vec![
            "r_10.png",
            "r_2.png",
            "r_1.png",
            "a.png",
            "r_02.png",
            "r_100.png",
            "b10.png",
            "b9.png",
        ];
        v.sort_by(|a, b| natural_cmp(a, b));
        assert_eq!(
            v,
            [
                "a.png",
                "b9.png",
                "b10.png",
                "r_1.png",
                "r_2.png",
                "r_02.png",
                "r_10.png",
                "r_100.png"
            ]
        );
        // Zero-padded names keep their plain order.
        let mut p: Vec<String> = (0..120).rev().map(|i| format!("{i:05}.png")).collect();
        p.sort_by(|a, b| natural_cmp(a, b));
        assert!(p.windows(2).all(|w| w[0] < w[1]));
    }
}
