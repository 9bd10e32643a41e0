// Shadows of the v2 directional light (SHADOWS 1, compiled in only for scenes with `light.shadows`): the
// light's transmittance T_L at a shaded point p, which multiplies the diffuse and specular terms
// (common/transfer.glsl's lighting; the ambient term is not shadowed).
//   composite: a shadow ray from p towards L (u_light_dir: the index-space displacement per world unit)
//   through the domain (the box, or the clip region under CLIP), marched at u_shadow_step with the
//   trapezoidal rule on the scene's own extinction (material(): the TF, gradient opacity, segments; masks
//   are zero extinction), T_L = exp(-tau); it stops once T_L < SHADOW_DONE.
//   isosurface: 0 when the half-line meets a sample with v >= iso_value (not masked) in the domain, else
//   1; a point whose value grows towards L (dot(grad v, L) > 0) shadows itself at once.
// No brick skipping along the shadow ray: its cost is (shaded samples) x (shadow samples), measured in
// docs/performance.md, and its error against the float64 reference in docs/accuracy.md.
#if SHADOWS
uniform vec3 u_light_dir;      // index-space displacement per WORLD unit along L (from p towards the light)
uniform float u_shadow_step;   // world

vec2 shadow_span(vec3 p) {
    Ray r = Ray(p, u_light_dir);
#if CLIP
    return clip_span(r);
#else
    return ray_box(r, vec3(0.0), u_dims - 1.0);
#endif
}

#if MODE == MODE_ISOSURFACE
float light_transmittance(vec3 p, vec3 g) {
    if (dot(g, u_light) > 0.0) return 0.0;  // the level lies straight towards the light
    vec2 span = shadow_span(p);
    if (!(span.x < span.y)) return 1.0;
    int n = min(int(ceil((span.y - span.x) / u_shadow_step)), u_max_steps);
    for (int k = 1; k <= n; ++k) {
        vec3 q = p + min(span.x + float(k) * u_shadow_step, span.y) * u_light_dir;
        if (sample_value(q) >= u_iso_value && !sample_masked(q)) return 0.0;
    }
    return 1.0;
}
#else
float light_transmittance(vec3 p, vec3 g) {
    vec2 span = shadow_span(p);
    if (!(span.x < span.y)) return 1.0;
    int n = min(int(ceil((span.y - span.x) / u_shadow_step)), u_max_steps);
    vec3 q = p + span.x * u_light_dir;
    float sa = extinction(material(q, sample_value(q)).a);
    float ta = span.x;
    float tau = 0.0;
    for (int k = 1; k <= n; ++k) {
        float tb = min(span.x + float(k) * u_shadow_step, span.y);
        q = p + tb * u_light_dir;
        float sb = extinction(material(q, sample_value(q)).a);
        tau += 0.5 * (min(sa, SIGMA_OPAQUE) + min(sb, SIGMA_OPAQUE)) * (tb - ta);
        if (tau > SHADOW_DONE_TAU) return 0.0;
        sa = sb;
        ta = tb;
    }
    return exp(-tau);
}
#endif
#endif
