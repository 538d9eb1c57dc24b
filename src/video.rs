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
    #[error(transparent)]
    Record(#[from] crate::frames_record::FramesError),
    #[error("{dir}: {count} of the job's {of} frames are not finished ({names}); render them first (every shard of a sharded job), then make the video")]
    Missing {
        dir: PathBuf,
        count: usize,
        of: usize,
        names: String,
    },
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

/// The colour frames of a render folder's job, in path order: the frames its record
/// (`frames.json`, [`crate::frames_record`]) lists, each finished with a colour image
/// (`NAME.png`); frames not finished are an error naming them. Nothing else in the folder
/// (plots, older frames of a longer path, other outputs) is taken.
pub fn job_frames(dir: &Path) -> Result<Vec<PathBuf>, VideoError> {
    let (names, done) = crate::frames_record::recorded_frames(dir)?;
    let missing: Vec<&String> = names
        .iter()
        .zip(&done)
        .filter(|(n, d)| !**d || !dir.join(format!("{n}.png")).is_file())
        .map(|(n, _)| n)
        .collect();
    if names.is_empty() {
        return Err(VideoError::NoFrames(dir.into()));
    }
    if !missing.is_empty() {
        let shown: Vec<&str> = missing.iter().take(8).map(|s| s.as_str()).collect();
        return Err(VideoError::Missing {
            dir: dir.into(),
            count: missing.len(),
            of: names.len(),
            names: format!(
                "{}{}",
                shown.join(", "),
                if missing.len() > shown.len() {
                    ", …"
                } else {
                    ""
                }
            ),
        });
    }
    Ok(names.iter().map(|n| dir.join(format!("{n}.png"))).collect())
}

fn decode(path: &Path) -> Result<image::RgbImage, VideoError> {
    crate::image_io::read_image(path)
        .map(|i| i.to_rgb8())
        .map_err(|e| VideoError::Frame {
            path: path.into(),
            reason: e.to_string(),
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
