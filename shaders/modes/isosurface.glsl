// Isosurface: the first point along the ray where v >= iso_value. A ray entering at or above it hits at
// the entry point; otherwise the first sample at or above it and the one before bracket the crossing,
// which is refined once after the march (ISO_REFINE_STEPS alternating secant / bisection steps, then a
// secant) so the surface shows no terraces. The hit is opaque (alpha 1), coloured c(iso_value), shaded when SHADING is on.
// Exact reconstruction: llvmpipe filters R8 with ~8-bit weights (1.6 data units off across a 0 -> 255
// cell; discrete GPUs do so for every format), which put the 8-bit MRI skin off the contract's surface
// (RMSE ~1e-2 at every sample distance, docs/accuracy.md). So the decision is the EXACT trilinear value
// (value_exact: the cell's 8 samples by texelFetch): the march stops at the first sample whose filtered
// value is within u_iso_margin (the host's bound on the filter's error) below the level or above it,
// and mode_end checks it exactly, marching on from it if it was a false candidate; the entry sample and
// the refinement are exact too. This is the EXACT_VALUES variant, which the host picks for 8-bit data;
// formats llvmpipe filters exactly (R16, R32F) use the filtered values throughout, at no extra cost.
// Crossings that lie wholly between two samples (features thinner than sample_distance) are missed.

#ifndef EXACT_VALUES
#define EXACT_VALUES 0
#endif
#if EXACT_VALUES
uniform float u_iso_margin;  // data units: |filtered - exact| <= this (host: per texture format)
#else
#define u_iso_margin 0.0
#endif

struct RayState {
    bool hit;
    vec3 p;      // the hit (after refinement), or the last sample while marching
    float v;
    vec3 pb;     // the first sample at or above iso (the bracket's far end), when not hit at entry
    float vb;
    bool bracket;
    float len;   // WORLD length of the segment p -> pb (the continuation's direction)
    bool masked_before;  // LABELS: the last sample was masked (outside the domain)
    bool entered;        // LABELS: the march paused at the domain's entry, after sample (p_in, v_in, len_in)
    vec3 p_in;
    float v_in;
    float len_in;
};

#if LABELS
// The domain's entry between a masked sample a and an unmasked one b: bisection on the mask (the edge
// of a nearest-sample label cell), ending on the unmasked side.
vec3 mask_edge(vec3 a, vec3 b) {
    for (int i = 0; i < ROLLED(12); ++i) {
        vec3 m = 0.5 * (a + b);
        if (sample_masked(m)) a = m; else b = m;
    }
    return b;
}
#endif

// The trilinear reconstruction at p from exactly fetched samples (nearest: the exact sample anyway).
float value_exact(vec3 p) {
#if INTERPOLATION == INTERP_NEAREST
    return value_nearest(p);
#else
    return value_trilinear(p);  // the cell's 8 samples by texelFetch (common/volume.glsl)
#endif
}

// The value that decides at p (v: the filtered one, when already fetched): exact in the EXACT_VALUES
// variant (the host picks it for 8-bit data), else the filtered value, exact there and 8x cheaper. A
// variant, not a uniform branch: llvmpipe runs an if's body whatever the condition, and the exact path
// in every program cost the exact formats ~1.4x the frame.
float value_iso(vec3 p, float v) {
#if EXACT_VALUES
    return value_exact(p);
#else
    return v;
#endif
}
float value_iso(vec3 p) {
#if EXACT_VALUES
    return value_exact(p);
#else
    return sample_value(p);
#endif
}

vec3 refine_crossing(vec3 pa, float va, vec3 pb, float vb) {
    // the exact field decides; where the filter's bracket is not one of the exact field (the filter's
    // error straddles the level), the crossing is within the filter error of that end
    va = value_iso(pa, va);
    vb = value_iso(pb, vb);
    if (va >= u_iso_value) return pa;
    if (vb < u_iso_value) return pb;
    // invariant: v(pa) < iso <= v(pb)
    for (int i = 0; i < ROLLED(ISO_REFINE_STEPS); ++i) {
        float w = (i % 2 == 0) ? clamp((u_iso_value - va) / (vb - va), 0.0, 1.0) : 0.5;
        vec3 pm = mix(pa, pb, w);
        float vm = value_iso(pm);
        if (vm >= u_iso_value) { pb = pm; vb = vm; } else { pa = pm; va = vm; }
    }
    return mix(pa, pb, clamp((u_iso_value - va) / (vb - va), 0.0, 1.0));
}

bool mode_begin(out RayState s, float v, vec3 p) {
    s.masked_before = sample_masked(p);
    s.entered = false;
    s.hit = !s.masked_before && value_iso(p, v) >= u_iso_value;
    s.bracket = false;
    s.p = s.pb = p;
    s.v = s.vb = v;
    s.len = 0.0;
    return !s.hit;
}

// The march only finds a candidate (the filtered value at or above the level less the margin); the
// exact check and the refinement run once, after the loop (mode_end), so the loop body stays one fetch
// and one compare (an exact check in the loop cost ~1.5x the frame on llvmpipe, even when not taken).
// mode_segment_unmasked: a sample inside the domain following one inside it (without LABELS: every one).
bool mode_segment_unmasked(inout RayState s, float v, vec3 p, float len) {
    if (v >= u_iso_value - u_iso_margin) {
        s.pb = p;
        s.vb = v;
        s.bracket = true;
        s.len = len;
        return false;
    }
    s.p = p;
    s.v = v;
    return true;
}

// LABELS: whether the ray's last sample was inside the domain, so that for an unmasked sample
// mode_segment is mode_segment_unmasked (the march's chunks no mask can reach, common/march.glsl)
bool mode_in_domain(RayState s) {
    return !s.masked_before;
}

bool mode_segment(inout RayState s, float v, vec3 p, float len) {
#if LABELS
    if (sample_masked(p)) {
        s.p = p;
        s.v = v;
        s.masked_before = true;
        return true;
    }
    if (s.masked_before) {  // the ray entered the domain since the last sample: pause, mode_resume goes on
        s.masked_before = false;
        s.entered = true;
        s.p_in = p;
        s.v_in = v;
        s.len_in = len;
        return false;
    }
#endif
    return mode_segment_unmasked(s, v, p, len);
}

#if LABELS
#define MODE_PAUSES 1
// After mode_segment ended the march: whether it goes on. The domain's entry is handled here, out of the
// per-sample loop (the march calls this once per chunk; llvmpipe ran the bisection, inside an if, at
// every sample there: ~6 % of the masked isosurface's frame): at or above the level at the entry, the
// entry is the hit; else a crossing may be bracketed from it, with the sample the march paused at.
bool mode_resume(inout RayState s) {
    if (!s.entered) return false;
    s.entered = false;
    vec3 e = mask_edge(s.p, s.p_in);
    float ve = value_iso(e);
    s.p = e;
    if (ve >= u_iso_value) {
        s.hit = true;
        return false;
    }
    s.v = ve;
    return mode_segment_unmasked(s, s.v_in, s.p_in, s.len_in);
}
#endif

#if EXACT_VALUES
// 8-bit data: the candidate s.pb may be a false one (exactly below the level). Confirm it, else march on
// from it on the same grid (u_step, the direction of the last segment) to the domain's exit, checking
// exactly only within the margin. Only rays passing within the margin of the level get here.
bool confirm_candidate(inout RayState s) {
    if (value_exact(s.pb) >= u_iso_value) return true;
    if (!(s.len > 0.0)) return false;
    vec3 dir = (s.pb - s.p) / s.len;  // index displacement per world unit
#if CLIP
    Ray rest;  // the rest of the ray, from pb: its exit from the clip region
    rest.origin = s.pb;
    rest.dir = dir;
    float texit = clip_span(rest).y;
#else
    vec3 hi = u_dims - 1.0;
    float texit = 3.0e38;             // world distance from pb to the box's exit
    for (int a = 0; a < 3; ++a) {
        if (abs(dir[a]) >= 1e-12) texit = min(texit, ((dir[a] > 0.0 ? hi[a] : 0.0) - s.pb[a]) / dir[a]);
    }
#endif
    int n = min(int(ceil(max(texit, 0.0) / u_step)), u_max_steps);
    vec3 start = s.pb;
    for (int k = 1; k <= n; ++k) {
        vec3 q = start + (k == n ? texit : float(k) * u_step) * dir;
        s.p = s.pb;
        s.pb = q;
        if (sample_value(q) >= u_iso_value - u_iso_margin && value_exact(q) >= u_iso_value
            && !sample_masked(q)) return true;
    }
    return false;
}
#endif

vec4 mode_end(RayState s, float ray_length) {
#if EXACT_VALUES
    if (s.bracket) s.bracket = confirm_candidate(s);
#endif
    if (s.bracket) {
        s.p = refine_crossing(s.p, s.v, s.pb, s.vb);
        s.hit = true;
    }
    if (!s.hit) return vec4(u_background, 0.0);
    vec3 c = u_iso_color;
#if LABELS
    int sg = segment_at(s.p);
    if (sg > 0) c = segment_look(sg).rgb;  // a listed segment replaces the surface colour
#endif
#if SHADING
    return vec4(shade(c, s.p), 1.0);
#else
    return vec4(c, 1.0);
#endif
}
