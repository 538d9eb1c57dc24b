// The official deterministic sample_pdf over `m` weights read through WEIGHT(k) (k in [0, m))
// and m+1 bins BIN(k); u = torch.linspace(0, 1, n) in float32. Twin: src/reference/sample.rs.
// Expects the includer to define WEIGHT(k), BIN(k) and to provide `float cdf_buf[MAX_SAMPLES]`.
#ifndef LIB_SAMPLE_PDF_GLSL
#define LIB_SAMPLE_PDF_GLSL

// torch.linspace(0, 1, n)[i] in float32: first half step·i, second half fma(−step, n−1−i, 1)
// (one rounding, as ATen's vectorised kernel). Twin: reference::sample::torch_linspace_f32.
float torch_linspace01(uint i, uint n) {
    if (n == 1u) return 0.0;
    precise float step = 1.0 / float(n - 1u);
    if (i < n / 2u) {
        precise float v = step * float(i);
        return v;
    }
    return fma(-step, float(n - 1u - i), 1.0);
}

// Counter-based uniform random numbers in [0, 1): PCG hash of (seed, ray, index), so every
// sample's number is reproducible and independent of the dispatch shape. No CPU twin yet:
// tests/train_gpu.rs checks its keying (a step recorded in chunks draws the whole step's
// numbers, bit for bit), not the numbers themselves.
uint pcg_hash(uint v) {
    uint state = v * 747796405u + 2891336453u;
    uint word = ((state >> ((state >> 28u) + 4u)) ^ state) * 277803737u;
    return (word >> 22u) ^ word;
}
float uniform01(uint seed, uint ray, uint index) {
    uint h = pcg_hash(seed ^ pcg_hash(ray ^ pcg_hash(index + 0x9e3779b9u)));
    return float(h >> 8u) * (1.0 / 16777216.0);
}

#endif
