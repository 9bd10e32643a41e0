// MIP / MinIP: m = max / min of v over the samples along the ray (entry and exit points included);
// pixel = alpha(m) c(m) + (1 - alpha(m)) background with the TF's own alpha (no length correction).
// The march stops once m reaches the data's max (min): nothing further can change it.

struct RayState {
    float m;
};

bool mode_begin(inout RayState s, float v, vec3 p) {
    s.m = v;
#if MODE == MODE_MIP
    return s.m < u_value_bounds.y;
#else
    return s.m > u_value_bounds.x;
#endif
}

bool mode_segment(inout RayState s, float v, vec3 p, float len) {
#if MODE == MODE_MIP
    s.m = max(s.m, v);
    return s.m < u_value_bounds.y;
#else
    s.m = min(s.m, v);
    return s.m > u_value_bounds.x;
#endif
}

vec4 mode_end(RayState s, float ray_length) {
    vec4 rgba = transfer(s.m);
    return vec4(rgba.a * rgba.rgb + (1.0 - rgba.a) * u_background, rgba.a);
}
