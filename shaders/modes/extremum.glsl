// MIP / MinIP: m = max / min of v along the ray inside the domain; pixel =
// alpha(m) c(m) + (1 - alpha(m)) background with the TF's own alpha (no length correction).
// The march keeps the extreme sample (entry and exit points included) and its two neighbours; after the
// loop a golden-section search between those neighbours (EXTREMUM_REFINE_STEPS evaluations) finds the
// extreme of the reconstruction between samples (the trilinear field's extreme along a ray often lies
// at a cell face, between samples), and m is the better of the two. The march stops, unrefined, once m
// reaches u_value_bounds (the data's max (min), or where the TF table turns constant if that comes first:
// binding.extremum_bounds): nothing further can change the pixel.

#if MODE == MODE_MIP
#define BETTER(a, b) ((a) > (b))
#else
#define BETTER(a, b) ((a) < (b))
#endif

struct RayState {
    float m;
    vec3 best;    // where m was sampled
    vec3 before;  // the sample before it (or it, at the entry)
    vec3 after;   // the sample after it (or it, at the exit)
    vec3 last;
    bool need_after;
    bool found;   // a sample inside the domain was seen (LABELS: masked samples are not)
};

// the march can stop once the extreme reaches the bound: nothing further can change the pixel
bool can_improve(float m) {
#if MODE == MODE_MIP
    return m < u_value_bounds.y;
#else
    return m > u_value_bounds.x;
#endif
}

bool mode_begin(out RayState s, float v, vec3 p) {
    s.m = v;
    s.best = s.before = s.after = s.last = p;
    s.need_after = true;
    s.found = !sample_masked(p);
#if LABELS
    if (!s.found) s.m = BETTER(1.0, 0.0) ? -3.4e38 : 3.4e38;  // anything in the domain beats it
#endif
    return can_improve(s.m);
}

// A sample inside the domain following one inside it (without LABELS: every sample).
bool mode_segment_unmasked(inout RayState s, float v, vec3 p, float len) {
    if (s.need_after) {
        s.after = p;
        s.need_after = false;
    }
    if (BETTER(v, s.m)) {
        s.m = v;
        s.before = s.last;
        s.best = s.after = p;
        s.need_after = true;
    }
    s.last = p;
    return can_improve(s.m);
}

// LABELS: whether the ray has been inside the domain, so that for an unmasked sample mode_segment is
// mode_segment_unmasked (the march's chunks no mask can reach, common/march.glsl)
bool mode_in_domain(RayState s) {
    return s.found;
}

bool mode_segment(inout RayState s, float v, vec3 p, float len) {
#if LABELS
    if (s.need_after) {
        s.after = p;
        s.need_after = false;
    }
    if (sample_masked(p)) {  // outside the domain: not a candidate
        s.last = p;
        return true;
    }
    if (!s.found) {
        s.found = true;
        s.m = v;
        s.before = s.last;
        s.best = s.after = s.last = p;
        s.need_after = true;
        return can_improve(s.m);
    }
#endif
    return mode_segment_unmasked(s, v, p, len);
}

float refine_extremum(RayState s) {
    // golden-section search for the extreme of v on the segment [before, after] (which holds `best`)
    const float INV_PHI = 0.6180339887;
    vec3 a = s.before;
    vec3 b = s.after;
    vec3 c = mix(b, a, INV_PHI);
    vec3 d = mix(a, b, INV_PHI);
    float vc = sample_value(c);
    float vd = sample_value(d);
    float m = s.m;
    for (int i = 0; i < ROLLED(EXTREMUM_REFINE_STEPS); ++i) {
        m = BETTER(vc, m) ? vc : m;
        m = BETTER(vd, m) ? vd : m;
        // one fetch per step, selected without a branch (llvmpipe would run both sides' fetches):
        // left keeps [a, d] with c as its new d; right keeps [c, b] with d as its new c
        bool left = BETTER(vc, vd);
        a = left ? a : c;
        b = left ? d : b;
        vec3 kept = left ? c : d;
        float vkept = left ? vc : vd;
        vec3 q = left ? mix(b, a, INV_PHI) : mix(a, b, INV_PHI);
        float vq = sample_value(q);
        c = left ? q : kept;
        vc = left ? vq : vkept;
        d = left ? kept : q;
        vd = left ? vkept : vq;
    }
    m = BETTER(vc, m) ? vc : m;
    return BETTER(vd, m) ? vd : m;
}

vec4 mode_end(RayState s, float ray_length) {
    if (!s.found) return vec4(u_background, 0.0);  // the whole ray is masked
    float m = s.m;
    if (can_improve(m) && ray_length > 0.0) m = refine_extremum(s);
    vec4 rgba = transfer(m);
    return vec4(rgba.a * rgba.rgb + (1.0 - rgba.a) * u_background, rgba.a);
}
