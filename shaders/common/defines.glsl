// Names of the structural #define values and the constants the techniques are documented with.
#define MODE_COMPOSITE 1
#define MODE_MIP 2
#define MODE_MINIP 3
#define MODE_AVERAGE 4
#define MODE_ISOSURFACE 5

#define MODEL_EMISSION_ABSORPTION 1
#define MODEL_EMISSION 2
#define MODEL_ABSORPTION 3

#define INTERP_LINEAR 1
#define INTERP_NEAREST 2

// Early ray termination (composite) is the uniform u_termination (common/uniforms.glsl; plan.py's
// EARLY_TERMINATION, 1e-4): what is left of the ray after T < 1e-4 can add at most
// T * max(colour, background) <= 1e-4 per channel, and alpha = 1 - T is then >= 0.9999.

// Extinction used for alpha = 1 ("opaque at once"): exp(-SIGMA_OPAQUE * d) is 0 for any d > 1e-28.
#define SIGMA_OPAQUE 1e30
// Shadow rays (common/shadow.glsl) stop once T_L < 1e-4 (optical depth ln 1e4) and take T_L = 0: the
// diffuse and specular terms it scales are <= 1, so the colour changes by < 1e-4.
#define SHADOW_DONE_TAU 9.2103404

// Isosurface refinement: this many alternating secant / bisection steps between the bracketing samples,
// then a final secant; exact for a field that is linear along the ray, and within sample_distance / 16
// of the crossing for any field (four bisections).
#define ISO_REFINE_STEPS 8

// A loop count the GLSL compiler cannot fold: it would unroll a loop of constant count, and on llvmpipe
// unrolled code costs a frame even where no lane of a SIMD group runs it (the MIP's refinement unrolled
// cost its goal frame ~1.2x, and a frame whose rays all missed 1.9x: docs/performance.md). u_zero is 0,
// from the host.
#define ROLLED(n) ((n) + u_zero)

// MIP / MinIP refinement: golden-section steps between the extreme sample's neighbours (a bracket of
// 2 sample_distance shrinks by 0.618 per step: 14 steps leave 2 d * 0.618^14 ~ d / 400).
#define EXTREMUM_REFINE_STEPS 14
