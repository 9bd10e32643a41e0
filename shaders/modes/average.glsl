// Average: m = (1/L) integral v ds by the trapezoidal rule over the samples (segment lengths are the
// true ones, so it is exact for a field linear along the ray); a ray that only touches the domain
// (L = 0) takes the value at that point. Pixel = alpha(m) c(m) + (1 - alpha(m)) background.

struct RayState {
    float sum;   // integral of v * u_value_norm so far (normalised: no overflow for huge values)
    float last;  // the previous sample's value
    float first;
};

bool mode_begin(out RayState s, float v, vec3 p) {
    s.sum = 0.0;
    s.last = v;
    s.first = v;
    return true;
}

bool mode_segment(inout RayState s, float v, vec3 p, float len) {
    s.sum += 0.5 * (s.last + v) * u_value_norm * len;
    s.last = v;
    return true;
}

vec4 mode_end(RayState s, float ray_length) {
    float m = ray_length > 0.0 ? (s.sum / ray_length) / u_value_norm : s.first;
    vec4 rgba = transfer(m);
    return vec4(rgba.a * rgba.rgb + (1.0 - rgba.a) * u_background, rgba.a);
}
