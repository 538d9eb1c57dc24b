//! `nerfpp video`: a render folder's colour frames to an H.264 MP4 (after sharded renders).

use super::VideoArgs;

/// `nerfpp video`: a render folder's colour frames to an MP4.
pub fn run(a: VideoArgs) -> anyhow::Result<()> {
    let frames = nerfpp::video::job_frames(&a.frames)?;
    let (n, w, h) = encode(&frames, &a.out, a.fps)?;
    println!(
        "{n} frames of {w}x{h} at {} fps -> {}",
        a.fps,
        a.out.display()
    );
    Ok(())
}

/// The ffmpeg executable: `$NERFPP_FFMPEG` where set, else `ffmpeg` on the PATH.
pub fn ffmpeg() -> String {
    std::env::var("NERFPP_FFMPEG")
        .ok()
        .filter(|s| !s.is_empty())
        .unwrap_or_else(|| "ffmpeg".into())
}

/// [`nerfpp::video::encode`] with [`ffmpeg`], its errors saying where the program came from.
pub fn encode(
    frames: &[std::path::PathBuf],
    out: &std::path::Path,
    fps: f64,
) -> anyhow::Result<(usize, u32, u32)> {
    use anyhow::Context as _;
    nerfpp::video::encode(frames, out, fps, &ffmpeg())
        .context("encoding the video (ffmpeg from NERFPP_FFMPEG, else the PATH)")
}
