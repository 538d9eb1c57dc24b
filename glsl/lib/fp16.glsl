// fp16 range helpers of the cooperative-matrix kernels (forward, backward, pack_f16).
#ifndef LIB_FP16_GLSL
#define LIB_FP16_GLSL

const float F16_MAX = 65504.0;

// x as fp16, clamped to the finite range: no Inf can reach a matrix operand.
float16_t to_f16(float x) { return float16_t(clamp(x, -F16_MAX, F16_MAX)); }

// The power of two that maps a row's largest |value| `mx` to [2^13, 2^14) — well inside fp16's
// normal range, with headroom for the products' sums — and 1 for a zero or non-finite row.
// Scaling by it and dividing it out again is exact in binary floating point.
float f16_row_scale(float mx) { return (mx > 0.0 && mx < 3.0e38) ? exp2(13.0 - floor(log2(mx))) : 1.0; }

#endif
