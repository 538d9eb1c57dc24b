// Positional encoding γ^L (official Embedder). Twin: src/reference/mlp_fwd.rs (embed).
// sin/cos of 2^k·x for k up to 9: the argument is exact in float32 (a power-of-two scale), and
// is reduced modulo 2π with a two-constant Cody–Waite step before the hardware sin/cos, whose
// accuracy is only specified on [-π, π].
#ifndef LIB_ENCODE_GLSL
#define LIB_ENCODE_GLSL

vec2 sincos_reduced(float y) {
    const float INV_2PI = 0.15915494309189535;
    const float C1 = 6.28125;                   // 8 significant bits: n·C1 is exact
    const float C2 = 0.0019353071795864769253;  // 2π − C1
    precise float n = round(y * INV_2PI);
    precise float r = (y - n * C1) - n * C2;
    return vec2(sin(r), cos(r));
}

// Entry `e` of the encoding of a `dim`-vector x with `freqs` octaves:
// [x, sin(2⁰x), cos(2⁰x), …]; block b = e / dim, component e % dim.
float embed_entry(float x_comp, uint block) {
    if (block == 0u) return x_comp;
    uint k = (block - 1u) / 2u;
    precise float y = x_comp * float(1u << k);
    vec2 sc = sincos_reduced(y);
    return ((block - 1u) & 1u) == 0u ? sc.x : sc.y;
}

#endif
