//! Which rays and grids a `--fast` probe of a job takes ([`crate::nerf::fast`]): its size (a
//! share of the exact job), its rays spread over the job's frames, and the occupancy grid's
//! resolution the job affords.

use crate::rays::Rays;

/// Up to `k` distinct indices of `0..n`, evenly spaced, the first and the last included
/// (`[0]` where n ≤ 1 or k ≤ 1).
pub fn evenly_spaced(n: usize, k: usize) -> Vec<usize> {
    let k = n.min(k).max(1);
    if k <= 1 {
        return vec![0];
    }
    (0..k).map(|i| i * (n - 1) / (k - 1)).collect()
}

/// Rays a probe takes (at most).
pub const PROBE_RAYS: usize = 4096;

/// Frames a job's probe spans at most (evenly spaced, the first and the last included).
pub const PROBE_FRAMES: usize = 16;
/// Fewest rays a probe takes (fewer, and its timings are the dispatches' fixed costs).
pub const MIN_PROBE_RAYS: usize = 512;
/// The share of the exact job's time a probe is sized to.
pub const PROBE_SHARE: f64 = 0.10;

/// Rays of a probe of `sets` knob sets on a job of `job_rays` rays. The probe renders its rays
/// timed once per set and twice exactly (plus 64 rays of warm-up each), and a set costs about
/// the exact render or less, so (sets + 2) probe renders take about PROBE_SHARE of the exact
/// job at PROBE_SHARE · job_rays / (sets + 2) rays; within [`MIN_PROBE_RAYS`]..=[`PROBE_RAYS`]
/// and never more than the job has.
pub fn probe_size(job_rays: usize, sets: usize) -> usize {
    let share = (PROBE_SHARE * job_rays as f64 / (sets + 2) as f64) as usize;
    share.clamp(MIN_PROBE_RAYS, PROBE_RAYS).min(job_rays)
}

/// The share of the exact job's MLP work the occupancy grids and density lattices of a probe
/// may take.
pub const GRID_SHARE: f64 = 0.05;

/// The grid resolution (cells per axis) a job affords: building its grids evaluates σ at
/// (res + 1)³ lattice corners per cascade level and volume, which should stay within
/// [`GRID_SHARE`] of the exact job's MLP evaluations (`job_rays` × the exact render's
/// evaluations per ray: each level's samples, the importance ones included, in both volumes).
/// The largest power of two from 16 up to `max` that does (16 where none does): a 96x72 job
/// of 8 frames of a 16+32 model affords 32, a 1280x720 path of 24 frames 128.
pub fn grid_for_job(job_rays: usize, config: &crate::model::ModelConfig, max: u32) -> u32 {
    let levels = config.cascade_samples.len().max(1);
    let mut per_ray = 0usize;
    let mut cumulative = 0usize;
    for &n in &config.cascade_samples {
        cumulative += n;
        per_ray += 2 * cumulative;
    }
    let afford = GRID_SHARE * job_rays as f64 * per_ray as f64 / (2 * levels) as f64;
    let mut res = 16u32.min(max);
    while res * 2 <= max && f64::from(res * 2 + 1).powi(3) <= afford {
        res *= 2;
    }
    res
}

/// A probe that spans a job: `rays` rays from up to [`PROBE_FRAMES`] of `cameras`, evenly
/// spaced over the job (the first and the last included), from stratified pixels of each
/// (keyed by the frame's place, so a re-run probes the same rays). Only those rays are made.
pub fn path_probe(cameras: &[crate::rays::Camera], min_depth: f32, rays: usize) -> Rays {
    let mut out = Rays::default();
    for (f, at) in path_probe_pixels(cameras, rays) {
        let r = crate::nerf::check::rays_at(&cameras[f], at.iter().map(|p| p.0), min_depth);
        out.origin.extend(r.origin);
        out.dir.extend(r.dir);
        out.min_depth.extend(r.min_depth);
    }
    out
}

/// The pixels of [`path_probe`]'s rays, in its order: per probed frame (its index in
/// `cameras`), its stratified `(pixel, weight)` draws ([`crate::nerf::check::stratified_pixels`]).
pub fn path_probe_pixels(
    cameras: &[crate::rays::Camera],
    rays: usize,
) -> Vec<(usize, Vec<(usize, f64)>)> {
    let n = cameras.len();
    let picks = evenly_spaced(n, PROBE_FRAMES);
    let mut out = Vec::new();
    let mut taken = 0;
    for (j, &f) in picks.iter().enumerate() {
        let Some(cam) = cameras.get(f) else { continue };
        // The rays left, shared by the frames left.
        let want = rays.saturating_sub(taken) / (picks.len() - j);
        let at = crate::nerf::check::stratified_pixels(
            cam.width,
            cam.height,
            want,
            (f as u64) << 32 | 0x9e37,
        );
        taken += at.len();
        out.push((f, at));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn picks_are_evenly_spaced_distinct_and_span_the_range() {
        assert_eq!(evenly_spaced(3, 4), vec![0, 1, 2]);
        assert_eq!(evenly_spaced(24, 4), vec![0, 7, 15, 23]);
        assert_eq!(evenly_spaced(1, 4), vec![0]);
        assert_eq!(evenly_spaced(40, 16).len(), 16);
    }

    #[test]
    fn grids_are_sized_to_the_job() {
        let c = crate::model::ModelConfig::tiny();
        assert_eq!(c.cascade_samples, vec![16, 32]);
        assert_eq!(grid_for_job(8 * 96 * 72, &c, 128), 32);
        assert_eq!(grid_for_job(24 * 1280 * 720, &c, 128), 128);
        assert_eq!(grid_for_job(24 * 1280 * 720, &c, 64), 64);
        assert_eq!(grid_for_job(10, &c, 128), 16);
        // A probe's share of a job, and its bounds.
        assert_eq!(probe_size(8 * 96 * 72, 7), 614);
        assert_eq!(probe_size(100, 7), 100);
        assert_eq!(probe_size(1 << 30, 7), PROBE_RAYS);
    }

    #[test]
    fn a_probe_spans_the_job_with_the_rays_asked_for() {
        let cam = |i: usize| crate::rays::Camera {
            width: 96,
            height: 72,
            intrinsics: [
                [72.0, 0.0, 48.0, 0.0],
                [0.0, 72.0, 36.0, 0.0],
                [0.0, 0.0, 1.0, 0.0],
                [0.0, 0.0, 0.0, 1.0],
            ],
            c2w: [
                [1.0, 0.0, 0.0, 0.01 * i as f64],
                [0.0, 1.0, 0.0, 0.0],
                [0.0, 0.0, 1.0, 0.0],
                [0.0, 0.0, 0.0, 1.0],
            ],
        };
        let cams: Vec<_> = (0..40).map(cam).collect();
        let p = path_probe(&cams, 1e-4, 614);
        // About the rays asked for (strata round up by at most a row per frame).
        assert!(
            p.len() >= 614 && p.len() <= 614 + PROBE_FRAMES * 10,
            "{}",
            p.len()
        );
        // From PROBE_FRAMES frames, the first and the last among them (told apart by origin).
        let mut origins: Vec<i64> = p
            .origin
            .iter()
            .map(|o| (o[0] * 1e4).round() as i64)
            .collect();
        origins.dedup();
        assert_eq!(origins.len(), PROBE_FRAMES);
        assert_eq!((origins[0], *origins.last().expect("frames")), (0, 3900));
        assert!(p.min_depth.iter().all(|&d| d == 1e-4));
        // Its pixels (what a probe's ground truth is read at) give its rays, in its order.
        let mut dirs = Vec::new();
        for (f, at) in path_probe_pixels(&cams, 614) {
            dirs.extend(crate::nerf::check::rays_at(&cams[f], at.iter().map(|p| p.0), 1e-4).dir);
        }
        assert_eq!(dirs, p.dir);
    }
}
