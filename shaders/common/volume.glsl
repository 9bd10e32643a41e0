// Reconstruction of the volume at an INDEX-space point p inside [0, n-1] (samples sit at vertices, GL
// texel centres at (i + 0.5) / n). Values are in DATA units (the stored values).
//   linear:  GL's trilinear filter at (p + 0.5) / n
//   nearest: the sample floor(p + 0.5) per axis, fetched exactly (texelFetch, no filter ambiguity)
// The gradient is always that of the trilinear reconstruction (the contract says so whatever the
// interpolation): central differences one index unit apart, one-sided on the domain's faces, converted
// to WORLD units.

float to_data(float texel) { return texel * u_value_affine.x + u_value_affine.y; }

float value_linear(vec3 p) {
    return to_data(texture(u_volume, (p + 0.5) / u_dims).r);
}

float value_nearest(vec3 p) {
    ivec3 i = clamp(ivec3(floor(p + 0.5)), ivec3(0), ivec3(u_dims) - 1);
    return to_data(texelFetch(u_volume, i, 0).r);
}

float sample_value(vec3 p) {
#if INTERPOLATION == INTERP_NEAREST
    return value_nearest(p);
#else
    return value_linear(p);
#endif
}

#if SHADING
vec3 gradient_world(vec3 p) {
    vec3 hi = min(p + 1.0, u_dims - 1.0);
    vec3 lo = max(p - 1.0, vec3(0.0));
    vec3 g = vec3(
        value_linear(vec3(hi.x, p.y, p.z)) - value_linear(vec3(lo.x, p.y, p.z)),
        value_linear(vec3(p.x, hi.y, p.z)) - value_linear(vec3(p.x, lo.y, p.z)),
        value_linear(vec3(p.x, p.y, hi.z)) - value_linear(vec3(p.x, p.y, lo.z))) / (hi - lo);
    return u_gradient_to_world * g;
}
#endif
