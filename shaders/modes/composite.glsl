// Composite: the emission-absorption integral, front to back, per segment between two samples a, b.
// Trapezoidal extinction: the segment's optical depth is tau = (sigma_a + sigma_b) / 2 * len and its
// colour the extinction-weighted mean of c_a, c_b; for homogeneous material this is exactly the TF's
// opacity corrected for the segment length, 1 - (1 - alpha)^(len / unit_distance), also for the shorter
// last segment. The segment form (front value, back value, length) is what pre-integration will replace.
//   emission_absorption: C += T c (1 - exp(-tau)), T *= exp(-tau); pixel = C + T background
//   emission:            E += (c_a sigma_a + c_b sigma_b) / 2 len; pixel = min(background + E, 1)
//   absorption:          pixel = T background
// alpha = 1 - T in every model. Early termination at T < ERT_TRANSMITTANCE (see defines.glsl).

struct RayState {
    vec3 color;   // accumulated C (or E)
    float T;      // transmittance so far
    vec3 cs;      // c * sigma of the last sample
    float sigma;  // sigma of the last sample
};

void classify(vec3 p, float v, out vec3 cs, out float sigma) {
    vec4 rgba = transfer(v);
    sigma = extinction(rgba.a);
#if MODEL == MODEL_ABSORPTION
    cs = vec3(0.0);
#else
    vec3 c = rgba.rgb;
#if SHADING
    if (sigma > 0.0) c = shade(c, p);  // a transparent sample adds nothing: skip its gradient
#endif
    cs = c * sigma;  // c >= 0, sigma <= SIGMA_OPAQUE: finite, never 0 * inf
#endif
}

// Empty space: the TF table gives alpha = 0 for v <= u_empty_below or v >= u_empty_above (host-computed
// from the table's entries, so exactly where the lookup would give 0). A segment between two such
// samples adds nothing in any volume model and the skeleton skips it. Only shaded variants skip: there
// it saves the gradient (~3x on llvmpipe, whose SIMD lanes pay for a branch either way); unshaded, the
// nested loop cost more than the lookups it saved (~15 %, demo head 384^2).
#if SHADING && !defined(NO_EMPTY_SKIP)  // NO_EMPTY_SKIP: for tests that compare with and without
#undef MODE_SKIPS_EMPTY
#define MODE_SKIPS_EMPTY 1
#endif
bool mode_is_empty(RayState s, float v) {
    return s.sigma == 0.0 && (v <= u_empty_below || v >= u_empty_above);
}

bool mode_begin(out RayState s, float v, vec3 p) {
    s.color = vec3(0.0);
    s.T = 1.0;
    classify(p, v, s.cs, s.sigma);
    return true;
}

bool mode_segment(inout RayState s, float v, vec3 p, float len) {
    vec3 cs;
    float sigma;
    classify(p, v, cs, sigma);
    float sum = s.sigma + sigma;
    if (sum > 0.0) {
        float tau = 0.5 * sum * len;
#if MODEL == MODEL_EMISSION
        s.color += 0.5 * (s.cs + cs) * len;
#elif MODEL == MODEL_EMISSION_ABSORPTION
        s.color += s.T * ((s.cs + cs) / sum) * one_minus_exp(tau);
#endif
        s.T -= s.T * one_minus_exp(tau);  // not T *= exp(-tau): exp(-tau) near 1 rounds to 2^-24 steps, biasing tiny tau
    }
    s.cs = cs;
    s.sigma = sigma;
#if MODEL == MODEL_EMISSION
    return !(s.T < ERT_TRANSMITTANCE && all(greaterThanEqual(s.color + u_background, vec3(1.0))));
#else
    return s.T >= ERT_TRANSMITTANCE;
#endif
}

vec4 mode_end(RayState s, float ray_length) {
#if MODEL == MODEL_EMISSION
    return vec4(min(u_background + s.color, vec3(1.0)), 1.0 - s.T);
#elif MODEL == MODEL_ABSORPTION
    return vec4(s.T * u_background, 1.0 - s.T);
#else
    return vec4(s.color + s.T * u_background, 1.0 - s.T);
#endif
}
