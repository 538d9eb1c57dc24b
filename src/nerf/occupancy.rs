//! Known-empty space: occupancy grids per cascade level and volume, so that the renderer can
//! leave out the samples where a net's density is negligible (`cull_*`, glsl/sample/cull.comp).
//!
//! Foreground: `res³` cells over the cube [-1, 1]³, which holds the unit sphere and so every
//! foreground sample. A cell is *occupied* when the level's foreground σ reaches `sigma_below`
//! at any of its 8 corners or its centre. Cells that do not touch the unit ball are never
//! sampled and stay clear.
//!
//! Background: its net sees (x', y', z', 1/r) with (x', y', z') on the unit sphere, so the grid
//! is `bg_res⁴` cells: a `bg_res³` cube over (x', y', z') times `bg_res` bins of 1/r ∈ [0, 1]
//! (`bg_res` = res / 4, at least 4). A cell is occupied when σ reaches `sigma_below` at any of
//! its direction points — the 8 cube corners and the centre, projected onto the sphere — times
//! the bin's two edges and middle. Cube cells that do not touch the sphere stay clear. The
//! first 1/r bin is always occupied: it holds the farthest sample, whose interval is infinite
//! (the official `HUGE_NUMBER`), so there any σ > 0 makes the sample opaque.
//!
//! Both grids are then dilated by one cell along every axis (the cells next to an occupied one,
//! diagonals included, become occupied): a margin for what the lattice misses between points.
//!
//! What leaving out a sample means is exactly this: σ = 0 and rgb = 0 there (no weight, no
//! colour), everything else as the exact render. The CPU twin of that approximation is
//! [`crate::reference::render::render_culled`]; how much it changes a render is measured (error
//! against time), never assumed — `nerfpp bench --knobs` lists it.
//!
//! The grid is built from the model itself ([`Occupancy::build`] with a σ evaluator: the GPU
//! MLP in [`crate::nerf::Renderer::occupancy`], the f64 twin in [`crate::reference::occupancy::twin_sigma`]).

use crate::model::Volume;
use crate::nerf::error::{RenderError, Setting};

/// Foreground occupancy grids of every cascade level of one model.
#[derive(Clone, Debug, PartialEq)]
pub struct Occupancy {
    /// Cells per axis.
    pub res: u32,
    /// The σ a cell must reach somewhere to be occupied: [foreground, background]. The
    /// background's σ is a density per unit of 1/r (its intervals are in 1/r), so the same
    /// opacity takes other values there.
    pub sigma_below: [f32; 2],
    /// Per level, foreground: `res³` bits in u32 words, cell (ix, iy, iz) at bit
    /// (iz·res + iy)·res + ix.
    pub levels: Vec<Vec<u32>>,
    /// Per level, background: `bg_res⁴` bits, cell (ix, iy, iz, iw) at bit
    /// ((iw·bg_res + iz)·bg_res + iy)·bg_res + ix.
    pub bg_levels: Vec<Vec<u32>>,
}

/// The background grid's resolution for a foreground resolution.
pub fn bg_res_for(res: u32) -> u32 {
    (res / 4).max(4)
}

/// What the thresholds `[fg, bg]` mean as opacity: α = 1 − exp(−σ·δ) collected over one
/// foreground cell edge (δ = 2 / res) and one background 1/r bin (δ = 1 / bg_res) by σ at the
/// threshold. A clear cell is one where σ stays below it, so a ray crossing the cell along an
/// edge collects less than this opacity there.
pub fn cell_opacity(thresholds: [f32; 2], res: u32) -> [f64; 2] {
    let alpha = |sigma: f32, delta: f64| 1.0 - (-(sigma as f64) * delta).exp();
    [
        alpha(thresholds[0], 2.0 / res as f64),
        alpha(thresholds[1], 1.0 / bg_res_for(res) as f64),
    ]
}

/// The background cell of point (x', y', z', 1/r), with the arithmetic of
/// glsl/lib/occupancy.glsl.
pub fn bg_cell(p: [f32; 4], res: u32) -> usize {
    let r = res as usize;
    let w = ((p[3] * res as f32).floor() as i64).clamp(0, res as i64 - 1) as usize;
    w * r * r * r + cell([p[0], p[1], p[2]], res)
}

/// Smallest and largest grid resolution accepted (`--empty-grid`).
pub const GRID_RES: std::ops::RangeInclusive<u32> = 4..=256;

/// The cell of point `p`, with the arithmetic of glsl/lib/occupancy.glsl (f32, no fused
/// multiply-add; points outside the cube clamp to its border cells).
pub fn cell(p: [f32; 3], res: u32) -> usize {
    let scale = 0.5 * res as f32;
    let c = |x: f32| (((x + 1.0) * scale).floor() as i64).clamp(0, res as i64 - 1) as usize;
    let r = res as usize;
    (c(p[2]) * r + c(p[1])) * r + c(p[0])
}

impl Occupancy {
    /// Checks that the grids hold `levels` cascade levels of whole grids at their resolution.
    pub fn check_fits(&self, levels: usize) -> Result<(), RenderError> {
        let words = Self::words_per_level(self.res);
        let bg_words = Self::bg_words_per_level(self.bg_res());
        let fits = |l: &[Vec<u32>], w: usize| l.len() == levels && l.iter().all(|l| l.len() == w);
        if !fits(&self.levels, words) || !fits(&self.bg_levels, bg_words) {
            return Err(RenderError::GridShape {
                fg_levels: self.levels.len(),
                bg_levels: self.bg_levels.len(),
                res: self.res,
                bg_res: self.bg_res(),
                levels,
            });
        }
        Ok(())
    }

    /// Checks that the device can hold the grids: each volume's words of every level in one
    /// storage buffer within `maxStorageBufferRange` (`setting`: the one that set `res`).
    pub fn check_device(
        &self,
        max_storage_buffer_range: u64,
        setting: Setting,
    ) -> Result<(), RenderError> {
        let levels = self.levels.len().max(self.bg_levels.len()) as u64;
        let fg = levels * Self::words_per_level(self.res) as u64 * 4;
        let bg = levels * Self::bg_words_per_level(self.bg_res()) as u64 * 4;
        let largest = fg.max(bg);
        if largest > max_storage_buffer_range {
            return Err(RenderError::setting(
                setting,
                self.res,
                format!(
                    "the occupancy grids take {:.1} MiB per volume, more than the device's maxStorageBufferRange ({:.1} MiB); use a smaller resolution",
                    largest as f64 / (1u64 << 20) as f64,
                    max_storage_buffer_range as f64 / (1u64 << 20) as f64
                ),
            ));
        }
        Ok(())
    }

    /// u32 words of one level's foreground grid.
    pub fn words_per_level(res: u32) -> usize {
        (res as usize).pow(3).div_ceil(32)
    }

    /// u32 words of one level's background grid.
    pub fn bg_words_per_level(bg_res: u32) -> usize {
        (bg_res as usize).pow(4).div_ceil(32)
    }

    /// Background cells per axis (of x', y', z' and of 1/r): [`bg_res_for`] the foreground's.
    pub fn bg_res(&self) -> u32 {
        bg_res_for(self.res)
    }

    /// Whether the cell holding `p` is occupied at `level`.
    pub fn occupied(&self, level: usize, p: [f32; 3]) -> bool {
        bit(&self.levels[level], cell(p, self.res))
    }

    /// Whether the background cell holding `p` = (x', y', z', 1/r) is occupied at `level`.
    pub fn bg_occupied(&self, level: usize, p: [f32; 4]) -> bool {
        bit(&self.bg_levels[level], bg_cell(p, self.bg_res()))
    }

    /// Fraction of the cells touching the unit ball that are occupied at `level`.
    pub fn occupied_fraction(&self, level: usize) -> f64 {
        let r = self.res as usize;
        occupied_share(&self.levels[level], r.pow(3), |c| touches_ball(c, self.res))
    }

    /// Fraction of the background cells over the sphere that are occupied at `level`.
    pub fn bg_occupied_fraction(&self, level: usize) -> f64 {
        let r = self.bg_res() as usize;
        let cube = r.pow(3);
        occupied_share(&self.bg_levels[level], r.pow(4), |c| {
            touches_sphere(c % cube, self.bg_res())
        })
    }

    /// All foreground words of every level, level after level (the device buffer's layout).
    pub fn words(&self) -> Vec<u32> {
        self.levels.concat()
    }

    /// All background words of every level, level after level.
    pub fn bg_words(&self) -> Vec<u32> {
        self.bg_levels.concat()
    }

    /// Builds the grids of `levels` cascade levels; `sigma.sigma(level, volume, points)` gives
    /// the level's σ of that volume at each point (in order; foreground points use xyz).
    pub fn build<E>(
        res: u32,
        sigma_below: [f32; 2],
        levels: usize,
        mut sigma: E,
    ) -> Result<Self, E::Error>
    where
        E: SigmaSource,
    {
        // NaN counts as occupied.
        let hit = |v: f32| v >= sigma_below[0] || v.is_nan();
        let bg_hit = |v: f32| v >= sigma_below[1] || v.is_nan();
        let bg_res = bg_res_for(res);
        let (fg_pts, fg_cells) = fg_lattice(res);
        let (bg_pts, bg_cells) = bg_lattice(bg_res);
        let mut fg = Vec::with_capacity(levels);
        let mut bg = Vec::with_capacity(levels);
        for level in 0..levels {
            let s = sigma.sigma(level, Volume::Fg, &fg_pts)?;
            let mut occ = vec![false; (res as usize).pow(3)];
            for (c, pts) in &fg_cells {
                occ[*c] = pts.iter().any(|&i| hit(s[i as usize]));
            }
            fg.push(pack_bits(&dilate(&occ, res as usize, 3)));
            let mut occ = vec![false; (bg_res as usize).pow(4)];
            if !sigma.has_background() {
                bg.push(pack_bits(&occ));
                continue;
            }
            let s = sigma.sigma(level, Volume::Bg, &bg_pts)?;
            let first_bin = (bg_res as usize).pow(3);
            for (c, pts) in &bg_cells {
                // The first 1/r bin holds the farthest sample, whose interval is infinite
                // (HUGE_NUMBER): any σ > 0 there is opaque, so that bin is never clear.
                occ[*c] = *c < first_bin || pts.iter().any(|&i| bg_hit(s[i as usize]));
            }
            bg.push(pack_bits(&dilate(&occ, bg_res as usize, 4)));
        }
        Ok(Self {
            res,
            sigma_below,
            levels: fg,
            bg_levels: bg,
        })
    }
}

/// Probe points, and per sampled cell (its index) the indices of its points among them.
type Lattice = (Vec<[f32; 4]>, Vec<(usize, Vec<u32>)>);

/// Points of a cube lattice, per sampled cell its index and points, and per corner of the
/// `(res + 1)³` lattice its point (`u32::MAX`: none).
type CubeLattice = (Vec<[f64; 3]>, Vec<(usize, Vec<u32>)>, Vec<u32>);

/// The cube lattice of the cells `keep` selects: their corners (each once) and centres, in
/// [-1, 1]³, per cell its index and the indices of its 9 points (8 corners, then centre), and
/// per lattice corner its index among the points.
pub(crate) fn cube_lattice(res: u32, keep: impl Fn(usize) -> bool) -> CubeLattice {
    let r = res as usize;
    let at = |i: usize| -1.0 + 2.0 * i as f64 / res as f64;
    let mid = |i: usize| -1.0 + (2.0 * i as f64 + 1.0) / res as f64;
    let mut index = vec![u32::MAX; (r + 1).pow(3)];
    let mut points = Vec::new();
    let mut cells = Vec::new();
    for c in (0..r * r * r).filter(|&c| keep(c)) {
        let (x, y, z) = (c % r, c / r % r, c / (r * r));
        let mut ids: Vec<u32> = (0..8)
            .map(|k| {
                let (cx, cy, cz) = (x + (k & 1), y + (k >> 1 & 1), z + (k >> 2));
                let id = (cz * (r + 1) + cy) * (r + 1) + cx;
                if index[id] == u32::MAX {
                    index[id] = points.len() as u32;
                    points.push([at(cx), at(cy), at(cz)]);
                }
                index[id]
            })
            .collect();
        ids.push(points.len() as u32);
        points.push([mid(x), mid(y), mid(z)]);
        cells.push((c, ids));
    }
    (points, cells, index)
}

pub(crate) fn to_f32(points: &[[f64; 3]]) -> Vec<[f32; 4]> {
    points
        .iter()
        .map(|p| [p[0] as f32, p[1] as f32, p[2] as f32, 0.0])
        .collect()
}

/// Foreground lattice: the corners and centres of every cell touching the unit ball.
fn fg_lattice(res: u32) -> Lattice {
    let (points, cells, _) = cube_lattice(res, |c| touches_ball(c, res));
    (to_f32(&points), cells)
}

/// Background lattice: per cube cell touching the sphere, its direction points (corners and
/// centre projected onto the sphere), times 1/r at every bin edge and middle; per 4-D cell the
/// indices of its 27 points.
fn bg_lattice(res: u32) -> Lattice {
    let r = res as usize;
    let (cube_pts, cube, _) = cube_lattice(res, |c| touches_sphere(c, res));
    let dirs: Vec<[f64; 3]> = cube_pts
        .iter()
        .map(|v| {
            let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
            [v[0] / n, v[1] / n, v[2] / n]
        })
        .collect();
    // 1/r values: bin edges k/res (k = 0..=res) at 2k, bin middles at 2k + 1.
    let ws: Vec<f32> = (0..=2 * r)
        .map(|j| (j as f64 / (2 * r) as f64) as f32)
        .collect();
    let nw = ws.len();
    let points: Vec<[f32; 4]> = dirs
        .iter()
        .flat_map(|d| {
            ws.iter()
                .map(move |&w| [d[0] as f32, d[1] as f32, d[2] as f32, w])
        })
        .collect();
    let mut cells = Vec::with_capacity(cube.len() * r);
    for (c, ids) in &cube {
        for iw in 0..r {
            let pts = ids
                .iter()
                .flat_map(|&d| (2 * iw..=2 * iw + 2).map(move |j| d * nw as u32 + j as u32))
                .collect();
            cells.push((iw * r * r * r + c, pts));
        }
    }
    (points, cells)
}

fn bit(words: &[u32], c: usize) -> bool {
    (words[c / 32] >> (c % 32)) & 1 != 0
}

/// Occupied share of the `n` cells of which `sampled` says they can hold a sample.
fn occupied_share(words: &[u32], n: usize, sampled: impl Fn(usize) -> bool) -> f64 {
    let (mut inside, mut occ) = (0usize, 0usize);
    for c in (0..n).filter(|&c| sampled(c)) {
        inside += 1;
        occ += usize::from(bit(words, c));
    }
    occ as f64 / inside.max(1) as f64
}

/// A σ evaluator for [`Occupancy::build`]: the net of `level` and `volume` at raw positions
/// (foreground: x, y, z; background: x', y', z', 1/r).
pub trait SigmaSource {
    type Error;
    fn sigma(
        &mut self,
        level: usize,
        volume: Volume,
        points: &[[f32; 4]],
    ) -> Result<Vec<f32>, Self::Error>;
    /// Whether the model has a background network (a bounded scene has none: its background
    /// grids are left clear, never evaluated, and no stage reads them).
    fn has_background(&self) -> bool {
        true
    }
}

/// Whether cell `c` of a `res³` grid over [-1, 1]³ touches the closed unit ball.
pub(crate) fn touches_ball(c: usize, res: u32) -> bool {
    let r = res as usize;
    let h = 2.0 / res as f64;
    let d = |i: usize| {
        let (lo, hi) = (-1.0 + h * i as f64, -1.0 + h * (i + 1) as f64);
        if hi < 0.0 {
            -hi
        } else if lo > 0.0 {
            lo
        } else {
            0.0
        }
    };
    let (x, y, z) = (d(c % r), d(c / r % r), d(c / (r * r)));
    x * x + y * y + z * z <= 1.0
}

/// Whether cube cell `c` of a `res³` grid over [-1, 1]³ meets the unit sphere (its box holds
/// points both inside and outside, or on it).
fn touches_sphere(c: usize, res: u32) -> bool {
    let r = res as usize;
    let h = 2.0 / res as f64;
    let (mut near, mut far) = (0.0, 0.0);
    for i in [c % r, c / r % r, c / (r * r)] {
        let (lo, hi) = (-1.0 + h * i as f64, -1.0 + h * (i + 1) as f64);
        let n = if hi < 0.0 {
            -hi
        } else if lo > 0.0 {
            lo
        } else {
            0.0
        };
        let f = lo.abs().max(hi.abs());
        near += n * n;
        far += f * f;
    }
    near <= 1.0 && far >= 1.0
}

/// Every cell within one step of an occupied one along each of `dims` axes (diagonals
/// included): a separable max filter, one axis at a time.
fn dilate(occ: &[bool], r: usize, dims: u32) -> Vec<bool> {
    let mut cur = occ.to_vec();
    for axis in 0..dims {
        let stride = r.pow(axis);
        let mut next = cur.clone();
        for (c, n) in next.iter_mut().enumerate() {
            let i = c / stride % r;
            *n = cur[c] || (i > 0 && cur[c - stride]) || (i + 1 < r && cur[c + stride]);
        }
        cur = next;
    }
    cur
}

fn pack_bits(occ: &[bool]) -> Vec<u32> {
    let mut words = vec![0u32; occ.len().div_ceil(32)];
    for (c, _) in occ.iter().enumerate().filter(|(_, &o)| o) {
        words[c / 32] |= 1 << (c % 32);
    }
    words
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_grid_larger_than_the_device_holds_is_an_error_naming_the_flag() {
        let res = 64;
        let g = Occupancy {
            res,
            sigma_below: [1.0; 2],
            levels: vec![vec![0; Occupancy::words_per_level(res)]; 2],
            bg_levels: vec![vec![0; Occupancy::bg_words_per_level(bg_res_for(res))]; 2],
        };
        // 2 levels x 64³ bits = 64 KiB for the foreground.
        let e = g
            .check_device(32 << 10, Setting::Grid)
            .expect_err("too large");
        assert!(
            matches!(&e, RenderError::Setting { setting: Setting::Grid, value, why }
                if value == "64" && why.contains("maxStorageBufferRange")),
            "{e}"
        );
        assert!(g.check_device(64 << 10, Setting::Grid).is_ok());
    }

    #[test]
    fn cells_clamp_and_index_like_the_shader() {
        assert_eq!(cell([-1.0, -1.0, -1.0], 4), 0);
        assert_eq!(cell([0.99, -1.0, -1.0], 4), 3);
        assert_eq!(cell([5.0, 5.0, 5.0], 4), 63);
        assert_eq!(cell([-0.49, 0.01, 0.51], 4), (3 * 4 + 2) * 4 + 1);
    }

    #[test]
    fn a_threshold_is_an_opacity_over_one_cell() {
        let [fg, bg] = cell_opacity([0.1, 2.0], 128);
        assert!(
            (fg - (1.0 - (-f64::from(0.1f32) * 2.0 / 128.0).exp())).abs() < 1e-15,
            "{fg}"
        );
        assert!((bg - (1.0 - (-2.0f64 / 32.0).exp())).abs() < 1e-15, "{bg}");
        // Finer cells collect less at the same σ.
        assert!(cell_opacity([0.1, 2.0], 256)[0] < fg);
    }

    #[test]
    fn a_single_dense_point_occupies_its_cells_and_their_neighbours() {
        // Foreground: σ = 1 only within 0.05 of (0.375, 0.375, 0.375); 8³ grid, cells 0.25
        // wide. Background: σ = 1 only near direction (1, 0, 0) at 1/r ≈ 0.3.
        struct Blob;
        impl SigmaSource for Blob {
            type Error = ();
            fn sigma(&mut self, _: usize, v: Volume, pts: &[[f32; 4]]) -> Result<Vec<f32>, ()> {
                Ok(pts
                    .iter()
                    .map(|p| {
                        let hit = match v {
                            Volume::Fg => {
                                p[..3]
                                    .iter()
                                    .map(|v| (v - 0.375) * (v - 0.375))
                                    .sum::<f32>()
                                    < 0.05 * 0.05
                            }
                            Volume::Bg => p[0] > 0.99 && (p[3] - 0.3).abs() < 0.07,
                        };
                        f32::from(u8::from(hit))
                    })
                    .collect())
            }
        }
        let g = Occupancy::build(8, [0.5; 2], 1, Blob).unwrap();
        // (0.375, ...) is the centre of cell (5, 5, 5): it and its 26 neighbours.
        let on: Vec<usize> = (0..512)
            .filter(|&c| g.levels[0][c / 32] >> (c % 32) & 1 == 1)
            .collect();
        assert_eq!(on.len(), 27);
        assert!(g.occupied(0, [0.375, 0.375, 0.375]));
        assert!(g.occupied(0, [0.2, 0.2, 0.6]));
        assert!(!g.occupied(0, [-0.5, 0.375, 0.375]));
        assert!(g.occupied_fraction(0) > 0.0 && g.occupied_fraction(0) < 0.1);
        // bg_res 4: direction (1, 0, 0) is a lattice corner shared by the 4 cube cells with
        // x index 3 and y, z indices 1 or 2; of the 1/r points only 0.25, the edge of bins 0
        // and 1, is within 0.07 of 0.3. Bin 0 is occupied anyway (the infinite last interval),
        // so dilation fills bin 1 everywhere and bin 2 next to the blob (x indices 2 and 3).
        assert_eq!(g.bg_res(), 4);
        assert!(g.bg_occupied(0, [1.0, 0.0, 0.0, 0.3]));
        assert!(g.bg_occupied(0, [-1.0, 0.0, 0.0, 0.01]));
        assert!(g.bg_occupied(0, [1.0, 0.0, 0.0, 0.6]));
        assert!(!g.bg_occupied(0, [-1.0, 0.0, 0.0, 0.6]));
        assert!(!g.bg_occupied(0, [1.0, 0.0, 0.0, 0.9]));
        // 56 cube cells meet the sphere: bins 0 and 1 (112) plus bin 2's 16 + 12 of 224.
        let f = g.bg_occupied_fraction(0);
        assert!((f - 140.0 / 224.0).abs() < 1e-12, "{f}");
        // Each volume its own threshold: above the blob's σ in the background only, the
        // foreground grid is the same and the background keeps only bin 0 and its dilation.
        let h = Occupancy::build(8, [0.5, 2.0], 1, Blob).unwrap();
        assert_eq!(h.levels, g.levels);
        assert!(!h.bg_occupied(0, [1.0, 0.0, 0.0, 0.6]));
        assert!(h.bg_occupied(0, [1.0, 0.0, 0.0, 0.3]));
        let f = h.bg_occupied_fraction(0);
        assert!((f - 112.0 / 224.0).abs() < 1e-12, "{f}");
    }

    #[test]
    fn dilation_is_one_cell_along_every_axis_diagonals_included() {
        let at = |x: usize, y: usize, z: usize, w: usize| ((w * 5 + z) * 5 + y) * 5 + x;
        let mut occ = vec![false; 5 * 5 * 5 * 5];
        occ[at(2, 2, 2, 2)] = true;
        let d = dilate(&occ, 5, 4);
        assert_eq!(d.iter().filter(|&&o| o).count(), 81);
        assert!(d[at(3, 1, 3, 1)]);
        assert!(!d[at(2, 2, 2, 0)]);
    }
}
