// Composite: the emission-absorption integral, front to back, per segment between two samples a, b.
// Two integrators of a segment (front value, back value, length), chosen by the PREINTEGRATION define:
//
// PREINTEGRATION 1 (emission_absorption and absorption; server/core/preintegration.py): the segment's
//   alpha and premultiplied colour C come from a 2D table over (front value, back value) built for
//   length u_step with the exact exponential, assuming the value runs linearly between the samples; TF
//   features between the two values (thin spikes, steps) keep their full integral. A segment of another
//   length (the last one, a jittered first one) scales the table's optical depth by len / u_step (exact
//   for the linear ramp) and keeps the segment's mean colour: C' = C alpha' / alpha. Shaded: the light
//   at the segment's midpoint (one gradient per segment), C' = min(C l.x + l.y alpha, alpha) per
//   channel (the contract's min(c (a + d |N.L|) + s |N.H|^p, 1), exact for constant c).
// PREINTEGRATION 0: trapezoidal extinction, tau = (sigma_a + sigma_b) / 2 * len and the colour the
//   extinction-weighted mean of c_a, c_b; for homogeneous material exactly the TF's opacity corrected
//   for the segment length, 1 - (1 - alpha)^(len / unit_distance), also for the shorter last segment.
//   Each sample's colour is shaded at the sample.
//   emission_absorption: C += T c (1 - exp(-tau)), T *= exp(-tau); pixel = C + T background
//   emission:            E += (c_a sigma_a + c_b sigma_b) / 2 len; pixel = min(background + E, 1)
//   absorption:          pixel = T background
// alpha = 1 - T in every model. Early termination at T < ERT_TRANSMITTANCE (see defines.glsl).

#if PREINTEGRATION
uniform sampler2D u_preint;  // (N x N) RGBA32F: [back, front] -> (C rgb premultiplied, alpha) for u_step
uniform vec3 u_pi_affine;    // texture coordinate of value v on either axis = (v * x) * y + z

struct RayState {
    vec3 color;  // accumulated C
    float T;     // transmittance so far
    float v;     // the segment's front: the last sample's value ...
    vec3 p;      // ... and position (index space)
};

bool mode_begin(out RayState s, float v, vec3 p) {
    s.color = vec3(0.0);
    s.T = 1.0;
    s.v = v;
    s.p = p;
    return true;
}

// -ln(1 - a) without cancellation for small a (the first dropped term of the series is a^5 / 5)
float optical_depth(float a) {
    if (a >= 1.0) return 1e30;
    return a < 0.01 ? a * (1.0 + a * (0.5 + a * (1.0 / 3.0 + a * 0.25))) : -log(1.0 - a);
}

bool mode_segment(inout RayState s, float v, vec3 p, float len) {
    vec4 seg = texture(u_preint, (vec2(s.v, v) * u_pi_affine.x) * u_pi_affine.y + u_pi_affine.z);
    float a = seg.a;
    vec3 c = seg.rgb;
    if (abs(len - u_step) > 1e-5 * u_step && a > 0.0) {  // first (jittered) or last segment: true length
        float a2 = one_minus_exp(optical_depth(a) * (len / u_step));
        c *= a2 / a;
        a = a2;
    }
#if SHADING
    if (a > 0.0) {
        vec2 l = lighting(0.5 * (s.p + p));
        c = min(c * l.x + l.y * a, vec3(a));
    }
#endif
#if MODEL == MODEL_EMISSION_ABSORPTION
    s.color += s.T * c;
#endif
    s.T -= s.T * a;
    s.v = v;
    s.p = p;
    return s.T >= ERT_TRANSMITTANCE;
}

vec4 mode_end(RayState s, float ray_length) {
#if MODEL == MODEL_ABSORPTION
    return vec4(s.T * u_background, 1.0 - s.T);
#else
    return vec4(s.color + s.T * u_background, 1.0 - s.T);
#endif
}

#else  // PREINTEGRATION 0: point-sampled TF, trapezoidal segments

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
#endif  // PREINTEGRATION
