// Occupancy grids, one bit per cell, bit i of a level's grid in word grid_word + i / 32. A clear
// bit means known-empty space: the net's σ stays below the grid's threshold there (see
// src/nerf/occupancy.rs for how they are built, and the twin of these functions).
// Foreground: res³ cells over the cube [-1, 1]³ (it holds the unit sphere), cell (ix, iy, iz)
// at i = (iz·res + iy)·res + ix. Background: res⁴ cells over (x', y', z') ∈ [-1, 1]³ and
// 1/r ∈ [0, 1], cell (ix, iy, iz, iw) at i = iw·res³ + the cube index.
#ifndef LIB_OCCUPANCY_GLSL
#define LIB_OCCUPANCY_GLSL

// Cell index of point p (points outside the cube clamp to its border cells).
uint occupancy_cell(vec3 p, uint res) {
    precise vec3 q = (p + 1.0) * (0.5 * float(res));
    uvec3 c = uvec3(clamp(ivec3(floor(q)), ivec3(0), ivec3(int(res) - 1)));
    return (c.z * res + c.y) * res + c.x;
}

// Cell index of background point p = (x', y', z', 1/r).
uint occupancy_bg_cell(vec4 p, uint res) {
    precise float q = p.w * float(res);
    uint w = uint(clamp(int(floor(q)), 0, int(res) - 1));
    return w * res * res * res + occupancy_cell(p.xyz, res);
}

#endif
