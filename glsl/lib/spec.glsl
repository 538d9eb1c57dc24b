// The specialisation constants several kernels share, declared once (the host sets them by
// name from the reflected kernel table, src/kernels.rs): the numeric mode; in a kernel that
// defines SPEC_COOPMAT before including this, the cooperative-matrix subgroup shape; with
// SPEC_BOUNDED, the bounded-scene background of the compositing kernels.
#ifndef LIB_SPEC_GLSL
#define LIB_SPEC_GLSL

// Numeric mode: false the official code's arithmetic and quirks, true robust (`NumericMode`).
layout(constant_id = 10) const bool ROBUST = false;

#ifdef SPEC_COOPMAT
// The fp16×fp16→fp32 subgroup shape M×N×K the device lists (nerf::coopmat::choose_shape); the
// fp16 arena pads every layer's inputs to K and its outputs to N and K.
layout(constant_id = 2) const uint CM_M = 16;
layout(constant_id = 3) const uint CM_N = 16;
layout(constant_id = 4) const uint CM_K = 16;
#endif

#ifdef SPEC_BOUNDED
// A bounded scene (no background network): the constant colour BG_RGB lies behind the
// foreground (composite_fwd: bg_rgb = bg_lambda·BG_RGB, bg_depth = 0; composite_bwd: no
// background gradient).
layout(constant_id = 11) const bool BOUNDED = false;
layout(constant_id = 12) const float BG_R = 0.0;
layout(constant_id = 13) const float BG_G = 0.0;
layout(constant_id = 14) const float BG_B = 0.0;
#endif

#endif
