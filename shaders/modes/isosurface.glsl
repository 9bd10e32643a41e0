// Isosurface: the first point along the ray where v >= iso_value. A ray entering at or above it hits at
// the entry point; otherwise the first sample at or above it and the one before bracket the crossing,
// which is refined once after the march (ISO_REFINE_STEPS alternating secant / bisection steps, then a
// secant) so the surface shows no terraces. The hit is opaque (alpha 1), coloured c(iso_value), shaded when SHADING is on.
// Crossings that lie wholly between two samples (features thinner than sample_distance) are missed.

struct RayState {
    bool hit;
    vec3 p;      // the hit (after refinement), or the last sample while marching
    float v;
    vec3 pb;     // the first sample at or above iso (the bracket's far end), when not hit at entry
    float vb;
    bool bracket;
};

vec3 refine_crossing(vec3 pa, float va, vec3 pb, float vb) {
    // invariant: v(pa) < iso <= v(pb)
    for (int i = 0; i < ISO_REFINE_STEPS; ++i) {
        float w = (i % 2 == 0) ? clamp((u_iso_value - va) / (vb - va), 0.0, 1.0) : 0.5;
        vec3 pm = mix(pa, pb, w);
        float vm = sample_value(pm);
        if (vm >= u_iso_value) { pb = pm; vb = vm; } else { pa = pm; va = vm; }
    }
    return mix(pa, pb, clamp((u_iso_value - va) / (vb - va), 0.0, 1.0));
}

bool mode_begin(out RayState s, float v, vec3 p) {
    s.hit = v >= u_iso_value;
    s.bracket = false;
    s.p = s.pb = p;
    s.v = s.vb = v;
    return !s.hit;
}

// The march only finds the bracket; the refinement runs once, after the loop (mode_end), so the loop
// body stays one fetch and one compare.
bool mode_segment(inout RayState s, float v, vec3 p, float len) {
    if (v >= u_iso_value) {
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
        s.p = refine_crossing(s.p, s.v, s.pb, s.vb);
        s.hit = true;
    }
    if (!s.hit) return vec4(u_background, 0.0);
#if SHADING
    return vec4(shade(u_iso_color, s.p), 1.0);
#else
    return vec4(u_iso_color, 1.0);
#endif
}
