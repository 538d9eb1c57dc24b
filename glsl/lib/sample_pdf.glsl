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

#endif
