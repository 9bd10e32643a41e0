// Isosurface: the first point along the ray where v >= iso_value. A ray entering at or above it hits at
// the entry point; otherwise the first sample at or above it and the one before bracket the crossing,
// which is refined once after the march (ISO_REFINE_STEPS alternating secant / bisection steps, then a
// secant) so the surface shows no terraces. The hit is opaque (alpha 1), coloured c(iso_value), shaded when SHADING is on.
// Exact reconstruction: llvmpipe filters R8 with ~8-bit weights (1.6 data units off across a 0 -> 255
// cell; discrete GPUs do so for every format), which put the 8-bit MRI skin off the contract's surface
// (RMSE ~1e-2 at every sample distance, docs/accuracy.md). So the decision is the EXACT trilinear value
// (value_exact: the cell's 8 samples by texelFetch): the march compares the filtered value, and a sample
// within u_iso_margin (the host's bound on the filter's error: 0 for formats llvmpipe filters exactly)
// below the level or above it is checked exactly; the entry sample and the refinement are exact too.
// The exact checks run only near the surface, where the march ends, so they cost little.
// Crossings that lie wholly between two samples (features thinner than sample_distance) are missed.

uniform float u_iso_margin;  // data units: |filtered - exact| <= this (host: per texture format)

struct RayState {
    bool hit;
    vec3 p;      // the hit (after refinement), or the last sample while marching
    float v;
    vec3 pb;     // the first sample at or above iso (the bracket's far end), when not hit at entry
    float vb;
    bool bracket;
};

// The trilinear reconstruction at p from exactly fetched samples (nearest: the exact sample anyway).
float value_exact(vec3 p) {
#if INTERPOLATION == INTERP_NEAREST
    return value_nearest(p);
#else
    vec3 q = clamp(p, vec3(0.0), u_dims - 1.0);
    ivec3 i = min(ivec3(floor(q)), ivec3(u_dims) - 2);
    vec3 f = q - vec3(i);
    float c000 = texelFetch(u_volume, i, 0).r;
    float c100 = texelFetch(u_volume, i + ivec3(1, 0, 0), 0).r;
    float c010 = texelFetch(u_volume, i + ivec3(0, 1, 0), 0).r;
    float c110 = texelFetch(u_volume, i + ivec3(1, 1, 0), 0).r;
    float c001 = texelFetch(u_volume, i + ivec3(0, 0, 1), 0).r;
    float c101 = texelFetch(u_volume, i + ivec3(1, 0, 1), 0).r;
    float c011 = texelFetch(u_volume, i + ivec3(0, 1, 1), 0).r;
    float c111 = texelFetch(u_volume, i + ivec3(1, 1, 1), 0).r;
    float c0 = mix(mix(c000, c100, f.x), mix(c010, c110, f.x), f.y);
    float c1 = mix(mix(c001, c101, f.x), mix(c011, c111, f.x), f.y);
    return to_data(mix(c0, c1, f.z));
#endif
}

vec3 refine_crossing(vec3 pa, vec3 pb) {
    // the exact field decides; where the filter's bracket is not one of the exact field (the filter's
    // error straddles the level), the crossing is within the filter error of that end
    float va = value_exact(pa);
    float vb = value_exact(pb);
    if (va >= u_iso_value) return pa;
    if (vb < u_iso_value) return pb;
    // invariant: v(pa) < iso <= v(pb)
    for (int i = 0; i < ISO_REFINE_STEPS; ++i) {
        float w = (i % 2 == 0) ? clamp((u_iso_value - va) / (vb - va), 0.0, 1.0) : 0.5;
        vec3 pm = mix(pa, pb, w);
        float vm = value_exact(pm);
        if (vm >= u_iso_value) { pb = pm; vb = vm; } else { pa = pm; va = vm; }
    }
    return mix(pa, pb, clamp((u_iso_value - va) / (vb - va), 0.0, 1.0));
}

bool mode_begin(out RayState s, float v, vec3 p) {
    s.hit = value_exact(p) >= u_iso_value;
    s.bracket = false;
    s.p = s.pb = p;
    s.v = s.vb = v;
    return !s.hit;
}

// The march only finds the bracket; the refinement runs once, after the loop (mode_end), so the loop
// body stays one fetch and one compare.
bool mode_segment(inout RayState s, float v, vec3 p, float len) {
    if (v >= u_iso_value - u_iso_margin && value_exact(p) >= u_iso_value) {
        s.pb = p;
        s.vb = v;
        s.bracket = true;
        return false;
    }
    s.p = p;
    s.v = v;
    return true;
}

vec4 mode_end(RayState s, float ray_length) {
    if (s.bracket) {
        s.p = refine_crossing(s.p, s.pb);
        s.hit = true;
    }
    if (!s.hit) return vec4(u_background, 0.0);
#if SHADING
    return vec4(shade(u_iso_color, s.p), 1.0);
#else
    return vec4(u_iso_color, 1.0);
#endif
}
