// The transfer function (a lookup table, see server/core/transfer.py for its resolution and error),
// extinction and the contract's shading.

vec4 transfer(float v) {
    return texture(u_tf, vec2((v * u_tf_affine.x) * u_tf_affine.y + u_tf_affine.z, 0.5));
}

// sigma(alpha) = -ln(1 - alpha) / unit_distance. A series below alpha = 0.01 keeps float32 precision
// (-log(1 - a) loses it to cancellation; the series' first dropped term is a^5/5 < 2e-11).
float extinction(float a) {
    if (a >= 1.0) return SIGMA_OPAQUE;
    float nl = a < 0.01 ? a * (1.0 + a * (0.5 + a * (1.0 / 3.0 + a * 0.25))) : -log(1.0 - a);
    return nl / u_unit_distance;
}

// 1 - exp(-x) without cancellation for small optical depths x.
float one_minus_exp(float x) {
    return x < 1e-3 ? x * (1.0 - x * (0.5 - x * (1.0 / 6.0))) : 1.0 - exp(-x);
}

#if SHADING  // only shaded variants hold gradient code
#if LIGHT
uniform vec3 u_half;  // v2 directional light: H = normalize(L + V), WORLD (L is u_light)
#endif
#if SHADOWS
float light_transmittance(vec3 p, vec3 g);  // common/shadow.glsl (it needs material(), defined later)
#endif
// The contract's light at p as (ambient + diffuse |N.L|, specular |N.H|^shininess), N = -grad v / |grad v|,
// the headlight's L = V = H, or (LIGHT) a directional light's L and H; a vanishing gradient gives
// (ambient + diffuse, 0). shade() applies it to a colour; the pre-integrated composite applies it to a
// segment's premultiplied colour.
vec2 lighting(vec3 p) {
    vec3 g = gradient_world(p);
    float len = length(g);
#if SHADOWS
    float tl = light_transmittance(p, g);  // T_L: the diffuse and specular terms only
#else
    float tl = 1.0;
#endif
    if (!(len > u_gradient_epsilon)) return vec2(u_ambient + u_diffuse * tl, 0.0);
    float nl = abs(dot(-g / len, u_light));
#if LIGHT
    float nh = min(abs(dot(-g / len, u_half)), 1.0);
#else
    float nh = nl;
#endif
    return vec2(u_ambient + u_diffuse * tl * nl, u_specular * tl * pow(nh, u_shininess));
}

// min(c (ambient + diffuse |N.L|) + specular |N.H|^shininess, 1)
vec3 shade(vec3 c, vec3 p) {
    vec2 l = lighting(p);
    return min(c * l.x + l.y, vec3(1.0));
}
#endif
