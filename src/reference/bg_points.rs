//! The twin of `bg_points` (glsl/sample/bg_points.comp): the inverted-sphere point
//! (x', y', z', 1/r) of a ray at inverse radius 1/r, in the numeric mode's mapping — the point
//! every background stage (sampling, the grid's cells, the MLP) works with.

use super::{sphere, V3};

/// The point (x', y', z', 1/r) of the ray `o + t·d` at inverse radius `depth`: the official
/// mapping ([`sphere::depth2pts_outside`]) or, `robust`, the one that stays accurate for rays
/// near the sphere's centre ([`sphere::depth2pts_outside_robust`]).
pub fn bg_point(o: V3, d: V3, depth: f64, robust: bool) -> [f64; 4] {
    if robust {
        sphere::depth2pts_outside_robust(o, d, depth)
    } else {
        sphere::depth2pts_outside(o, d, depth).0
    }
}
