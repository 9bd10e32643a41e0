// The material at a sample: the TF's colour and alpha, changed by the v2 fields compiled in.
//   GRADIENT_OPACITY (composite): alpha(v) G(|grad v|), G a table over the gradient magnitude (data units
//   per world unit, the trilinear gradient of common/volume.glsl) sampled like the TF (server/core/
//   transfer.py's table over [first, last] point, constant beyond); the colour is unchanged.
//   LABELS: a listed segment's colour and opacity replace the TF's (common/labels.glsl).
// Without them, material() is transfer() and compiles to the same code.
#if GRADIENT_OPACITY
uniform sampler2D u_gop;     // (N x 1) RGBA32F, G in .a
uniform vec3 u_gop_affine;   // coordinate of |gradient_world| (already times u_value_norm): (g x) y + z

float gradient_factor(vec3 p) {
    float g = length(gradient_world(p));
    return texture(u_gop, vec2((g * u_gop_affine.x) * u_gop_affine.y + u_gop_affine.z, 0.5)).a;
}
#endif

vec4 material(vec3 p, float v) {
    vec4 rgba = transfer(v);
#if LABELS
    int s = segment_at(p);
    if (s > 0) rgba = segment_look(s);  // a listed segment replaces the TF's colour and alpha (0: a mask)
#endif
#if GRADIENT_OPACITY
    if (rgba.a > 0.0) rgba.a *= gradient_factor(p);  // a transparent sample stays so: skip its gradient
#endif
    return rgba;
}
