// Composite: the emission-absorption integral, front to back, per segment between two samples a, b.
// Two integrators of a segment (front value, back value, length), chosen by the PREINTEGRATION define:
//
// PREINTEGRATION 1 (emission_absorption and absorption; server/core/preintegration.py has the maths and
//   its float64 twin): the value is taken to run linearly between the two samples and the segment is
//   integrated EXACTLY over the transfer function's pieces (between consecutive TF points alpha and c
//   are linear): it is split where its value crosses a TF point, each part gets its exact optical depth
//   (the mean of -ln(1 - alpha) in closed form) and its colour from the exact depths of the part and of
//   its first half; the parts are composited front to back. No table, so nothing depends on the data
//   range or on how narrow a TF feature is. The piece of the current value rides along the ray (found by
//   a binary search once, at the entry), so a segment that crosses no TF point is one part. Every
//   segment (the last and a jittered first one too) is integrated with its true length. Shaded: the
//   light at the segment's midpoint (one gradient per segment), C' = min(C l.x + l.y alpha, alpha) per
//   channel (the contract's min(c (a + d |N.L|) + s |N.H|^p, 1), exact for constant c).
// PREINTEGRATION 0: trapezoidal extinction, tau = (sigma_a + sigma_b) / 2 * len and the colour the
//   extinction-weighted mean of c_a, c_b; for homogeneous material exactly the TF's opacity corrected
//   for the segment length, 1 - (1 - alpha)^(len / unit_distance), also for the shorter last segment.
//   Each sample's colour is shaded at the sample.
//   emission_absorption: C += T c (1 - exp(-tau)), T *= exp(-tau); pixel = C + T background
//   emission:            E += (c_a sigma_a + c_b sigma_b) / 2 len; pixel = min(background + E, 1)
//   absorption:          pixel = T background
// alpha = 1 - T in every model. Early termination at T < u_termination (see defines.glsl).

#if PREINTEGRATION
uniform sampler2D u_pieces;  // (P x 3) RGBA32F, preintegration.Pieces.texture: row 0 (lo, hi) of piece p
                             // in values times u_value_norm, row 1 the TF at lo (from above), row 2 at hi
                             // (from below); pieces 0 and P - 1 are the constant ends (+-1e30)
uniform int u_piece_count;

struct Piece {
    vec2 span;  // [lo, hi) in normalised values
    vec4 lo;    // rgba at lo, from above
    vec4 hi;    // rgba at hi, from below
};

Piece fetch_piece(int i) {
    Piece q;
    q.span = texelFetch(u_pieces, ivec2(i, 0), 0).xy;
    q.lo = texelFetch(u_pieces, ivec2(i, 1), 0);
    q.hi = texelFetch(u_pieces, ivec2(i, 2), 0);
    return q;
}

// The piece holding v: the last one with lo <= v (at a TF point, the piece above: the contract's value).
int find_piece(float v) {
    int lo = 0;
    int hi = u_piece_count - 1;
    while (lo < hi) {
        int mid = (lo + hi + 1) / 2;
        if (texelFetch(u_pieces, ivec2(mid, 0), 0).x <= v) lo = mid;
        else hi = mid - 1;
    }
    return lo;
}

vec4 piece_at(Piece q, float v) {
    return mix(q.lo, q.hi, clamp((v - q.span.x) / (q.span.y - q.span.x), 0.0, 1.0));
}

struct RayState {
    vec3 color;  // accumulated C
    float T;     // transmittance so far
    float v;     // the segment's front: the last sample's value (normalised) ...
    vec3 p;      // ... its position (index space) ...
    int piece;   // ... and the TF piece holding it
    Piece q;
};

bool mode_begin(out RayState s, float v, vec3 p) {
    s.color = vec3(0.0);
    s.T = 1.0;
    s.v = v * u_value_norm;
    s.p = p;
    s.piece = find_piece(s.v);
    s.q = fetch_piece(s.piece);
    return true;
}

// -ln(1 - a) without cancellation for small a (the first dropped term of the series is a^5 / 5); nl is
// -ln(1 - a) as the caller has it (its log is shared, see add_part)
float optical_depth(float a, float nl) {
    if (a >= 1.0) return SIGMA_OPAQUE;
    return a < 0.01 ? a * (1.0 + a * (0.5 + a * (1.0 / 3.0 + a * 0.25))) : nl;
}

float xlogx(float b, float lnb) { return b > 0.0 ? b * lnb : 0.0; }

// The mean of -ln(1 - alpha) for alpha linear from a0 to a1: with b = 1 - alpha,
// 1 - (b0 ln b0 - b1 ln b1) / (b0 - b1); its series in r = (b0 - b1) / (b0 + b1) when the ends are close.
// am = (a0 + a1) / 2; l0, l1, lm: ln b0, ln b1, ln bm (bm = 1 - am), computed once per part by add_part
// (llvmpipe runs both sides of a branch for the whole SIMD group, so each log is paid wherever it appears).
float mean_extinction(float b0, float b1, float am, float l0, float l1, float lm) {
    float bm = 0.5 * (b0 + b1);
    if (!(bm > 0.0)) return SIGMA_OPAQUE;  // opacity 1 along the whole part: opaque at once
    float r = 0.5 * (b0 - b1) / bm;
    if (abs(r) < 0.1) {
        float r2 = r * r;
        return optical_depth(am, -lm) + r2 * (1.0 / 6.0 + r2 * (1.0 / 20.0 + r2 * (1.0 / 42.0)));
    }
    return 1.0 - (xlogx(b0, l0) - xlogx(b1, l1)) / (b0 - b1);
}

float expm1_small(float x) {  // e^x - 1 for |x| <= 1
    return abs(x) < 1e-3 ? x * (1.0 + x * (0.5 + x * (1.0 / 6.0))) : exp(x) - 1.0;
}

// 1 - e^-x from e = e^-x, without cancellation for small x
float one_minus(float x, float e) {
    return x < 1e-3 ? x * (1.0 - x * (0.5 - x * (1.0 / 6.0))) : 1.0 - e;
}

// Where the emission of a part of constant extinction and depth x is centred: 1/x - 1/(e^x - 1), from
// e = e^-x and a = 1 - e^-x (1/(e^x - 1) = e / a).
float w0(float x, float e, float a) {
    if (x < 0.5) return 0.5 - x * (1.0 / 12.0 - x * x * (1.0 / 720.0 - x * x * (1.0 / 30240.0)));
    return 1.0 / x - e / a;
}

// integral_0^1 t (1 - t) e^(-x t) dt, from e = e^-x
float e12(float x, float e) {
    if (x < 1.0) {
        return 1.0 / 6.0 - x * (1.0 / 12.0 - x * (1.0 / 40.0 - x * (1.0 / 180.0 - x * (1.0 / 1008.0
               - x * (1.0 / 6720.0 - x * (1.0 / 51840.0 - x * (1.0 / 453600.0)))))));
    }
    return x > 1e12 ? 0.0 : (x - 2.0 + (x + 2.0) * e) / (x * x * x);
}

// preintegration.colour_weight: the emission of a part is (c0 + (c1 - c0) w) alpha, from the exact
// depths of the part (tau, alpha = 1 - e^-tau, e = e^-tau) and of its first half (tau_half).
float colour_weight(float tau, float e, float alpha, float tau_half) {
    float tau2 = tau - tau_half;
    float e_half = exp(-tau_half);
    float e2 = exp(-tau2);
    float a_half = one_minus(tau_half, e_half);
    float a2 = one_minus(tau2, e2);
    float q = e_half * a2 / alpha;  // the share absorbed in the second half
    if (abs(tau_half - 0.5 * tau) > 1.0) {  // very different halves: constant extinction in each
        return 0.5 * (1.0 - q) * w0(tau_half, e_half, a_half) + q * (0.5 + 0.5 * w0(tau2, e2, a2));
    }
    float kappa = expm1_small(0.5 * tau - tau_half);
    return clamp(w0(tau, e, alpha) + 4.0 * kappa * e12(tau, e) / alpha, 0.5 * q, 0.5 + 0.5 * q);
}

// Adds a part (TF fa where the ray enters it, fb where it leaves, world length l) behind the segment's
// parts so far: c premultiplied, a = 1 - their transmittance (kept as alpha: no 1 - tiny rounding).
// Four logs (b at the part's ends, middle and first quarter) and four exps (e^-tau of the part, of its
// halves, and the colour rule's correction) in all.
void add_part(inout vec3 c, inout float a, vec4 fa, vec4 fb, float l) {
    float a0 = min(fa.a, 1.0);
    float a1 = min(fb.a, 1.0);
    float am = 0.5 * (a0 + a1);
    float aq = 0.5 * (a0 + am);
    float b0 = 1.0 - a0;
    float b1 = 1.0 - a1;
    float bm = 1.0 - am;
    float bq = 1.0 - aq;
    float l0 = log(max(b0, 1e-30));  // b = 0 (alpha 1): xlogx and the opaque tests take it, not the log
    float l1 = log(max(b1, 1e-30));
    float lm = log(max(bm, 1e-30));
    float lq = log(max(bq, 1e-30));
    float k = l / u_unit_distance;
    float tau = k * mean_extinction(b0, b1, am, l0, l1, lm);
    if (!(tau > 0.0)) return;
    float tau_half = 0.5 * k * mean_extinction(b0, bm, aq, l0, lm, lq);
    float e = exp(-tau);
    float ap = one_minus(tau, e);
    vec3 cp = mix(fa.rgb, fb.rgb, colour_weight(tau, e, ap, tau_half)) * ap;
    c += (1.0 - a) * cp;
    a += (1.0 - a) * ap;
}

bool mode_segment(inout RayState s, float v_data, vec3 p, float len) {
    float v = v_data * u_value_norm;
    vec3 c = vec3(0.0);
    float a = 0.0;
    // The pieces from s.v's to v's, a part in each; a segment of constant value (dv = 0) is one part of
    // the whole length. No separate branch for that: llvmpipe would run both for the SIMD group.
    bool up = v > s.v;
    float dv = abs(v - s.v);
    float x = s.v;
    for (int guard = 0; guard < u_piece_count; ++guard) {
        float end = up ? min(v, s.q.span.y) : max(v, s.q.span.x);
        add_part(c, a, piece_at(s.q, x), piece_at(s.q, end), dv > 0.0 ? len * (abs(end - x) / dv) : len);
        bool last = up ? v < s.q.span.y || s.piece >= u_piece_count - 1 : v >= s.q.span.x || s.piece <= 0;
        if (last) break;
        x = end;
        s.piece += up ? 1 : -1;
        s.q = fetch_piece(s.piece);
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
    return s.T >= u_termination;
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
    vec4 rgba = material(p, v);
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
    return !(s.T < u_termination && all(greaterThanEqual(s.color + u_background, vec3(1.0))));
#else
    return s.T >= u_termination;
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
