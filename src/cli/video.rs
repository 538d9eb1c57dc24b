//! `nerfpp video`: a render folder's colour frames to an H.264 MP4 (after sharded renders).

use super::VideoArgs;

/// `nerfpp video`: a render folder's colour frames to an MP4.
pub fn run(a: VideoArgs) -> anyhow::Result<()> {
    let frames = nerfpp::video::rgb_frames(&a.frames)?;
    anyhow::ensure!(
        !frames.is_empty(),
        "{}: no colour frames (NAME.png) in the folder",
        a.frames.display()
    );
    let (n, w, h) = nerfpp::video::encode(&frames, &a.out, a.fps)?;
    println!(
        "{n} frames of {w}x{h} at {} fps -> {}",
        a.fps,
        a.out.display()
    );
    Ok(())
}
