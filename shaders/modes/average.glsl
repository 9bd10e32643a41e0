// Average: m = (1/L) integral v ds by the trapezoidal rule over the samples (segment lengths are the
// true ones, so it is exact for a field linear along the ray); a ray that only touches the domain
// (L = 0) takes the value at that point. Pixel = alpha(m) c(m) + (1 - alpha(m)) background.

struct RayState {
    float sum;   // integral of v * u_value_norm so far (normalised: no overflow for huge values)
    float last;  // the previous sample's value
    float first;
    bool last_in;  // whether the previous sample is inside the domain (LABELS: not masked)
    float length;  // LABELS: the length inside the domain (trapezoid over the samples' inside-ness)
};

bool mode_begin(out RayState s, float v, vec3 p) {
    s.sum = 0.0;
    s.last = v;
    s.first = v;
    s.last_in = !sample_masked(p);
    s.length = 0.0;
    return true;
}

bool mode_segment(inout RayState s, float v, vec3 p, float len) {
#if LABELS
    bool in_domain = !sample_masked(p);
    float wa = s.last_in ? 0.5 : 0.0;
    float wb = in_domain ? 0.5 : 0.0;
    s.sum += (wa * s.last + wb * v) * u_value_norm * len;
    s.length += (wa + wb) * len;
    s.last_in = in_domain;
#else
    s.sum += 0.5 * (s.last + v) * u_value_norm * len;
#endif
    s.last = v;
    return true;
}

vec4 mode_end(RayState s, float ray_length) {
#if LABELS
    if (!(s.length > 0.0) && !(ray_length == 0.0 && s.last_in)) return vec4(u_background, 0.0);
    ray_length = s.length > 0.0 ? s.length : 0.0;
#endif
    float m = ray_length > 0.0 ? (s.sum / ray_length) / u_value_norm : s.first;
    vec4 rgba = transfer(m);
    return vec4(rgba.a * rgba.rgb + (1.0 - rgba.a) * u_background, rgba.a);
}
