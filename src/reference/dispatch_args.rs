//! The twin of `dispatch_args` (glsl/sample/dispatch_args.comp): the workgroup grid of the
//! fused MLP over a compacted list of `live` samples, for an indirect dispatch; and of
//! `dispatch_args_slices` (glsl/sample/dispatch_args_slices.comp): the layered MLP's grids over
//! the slices of such a list.

use crate::abi::render::MAX_GROUPS_X;

/// ⌈live / per_group⌉ workgroups, at most [`MAX_GROUPS_X`] in x and the rest in y; x is at
/// least 1 so that the grid is valid, y is 0 where the list is empty (no work).
pub fn dispatch_args(live: u32, per_group: u32) -> [u32; 3] {
    let groups = live.div_ceil(per_group);
    let gx = groups.clamp(1, MAX_GROUPS_X as u32);
    [gx, if groups == 0 { 0 } else { groups.div_ceil(gx) }, 1]
}

/// The grids of slices `slice0 .. slice0 + n_slices` of a list of `live` samples, each slice
/// `slice_tiles` tiles of 64: for every slice and every x extent of `gx`, `(gx, tiles, 1)` with
/// `tiles` the slice's ⌈remaining samples / 64⌉ (0 past the list's end), slice by slice.
pub fn slices(
    live: u32,
    slice0: u32,
    n_slices: u32,
    slice_tiles: u32,
    gx: &[u32],
) -> Vec<[u32; 3]> {
    (slice0..slice0 + n_slices)
        .flat_map(|s| {
            let rest = live.saturating_sub(s * slice_tiles * 64);
            let tiles = rest.div_ceil(64).min(slice_tiles);
            gx.iter().map(move |&x| [x, tiles, 1])
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::dispatch_args;

    /// Where the list has samples, the indirect grid is the host's grid for the same count
    /// (so a compacted MLP indexes its samples as a direct one does); an empty list runs no
    /// workgroup.
    #[test]
    fn the_indirect_grid_is_the_hosts_and_empty_lists_run_nothing() {
        let max = crate::abi::render::MAX_GROUPS_X as u32;
        for per_group in [1u32, 8, 64, 96] {
            for live in [
                1u32,
                7,
                63,
                64,
                65,
                1000,
                max * per_group,
                max * per_group + 1,
            ] {
                assert_eq!(
                    dispatch_args(live, per_group),
                    crate::gpu::grid(live as usize, per_group),
                    "{live} samples, {per_group} per group"
                );
            }
            assert_eq!(dispatch_args(0, per_group), [1, 0, 1]);
        }
    }
}
