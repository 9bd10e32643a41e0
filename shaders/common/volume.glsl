// Reconstruction of the volume at an INDEX-space point p inside [0, n-1] (samples sit at vertices, GL
// texel centres at (i + 0.5) / n). Values are in DATA units (the stored values).
//   linear:  GL's trilinear filter at (p + 0.5) / n (exact to ~6e-8 for R16 / R32F on llvmpipe; R8 and
//            every format on discrete GPUs filter with 8-bit weights: up to 1/256 of a cell's step)
//   nearest: the sample floor(p + 0.5) per axis, fetched exactly (texelFetch, no filter ambiguity)
//   linear with GRADIENT_CORNERS and without PREINTEGRATION (trapezoidal composite, when the corner
//            texture fits the GPU budget): the exact trilinear interpolant of the cell's 8 samples from 2
//            fetches of u_corners (below), no filter weights involved: exact for R8 too, and 12-21 %
//            faster than the filter on 8-bit data (docs/performance.md).
//   linear with PREINTEGRATION and EXACT_VALUES (8-bit data): the same exact interpolant, from the
//            corner texture when bound, else from 8 texelFetch: the pre-integrated segments resolve TF
//            features of any width, so the R8 filter's error (0.07 data units on a 17-unit cell) showed
//            as 2e-2 RMSE on 1-unit spikes (tests/gl/test_sharp_tf.py).
// The gradient is always that of the trilinear reconstruction (the contract says so whatever the
// interpolation), in WORLD units.

float to_data(float texel) { return texel * u_value_affine.x + u_value_affine.y; }

float value_linear(vec3 p) {
    return to_data(texture(u_volume, (p + 0.5) * u_inv_dims).r);
}

float value_nearest(vec3 p) {
    ivec3 i = clamp(ivec3(floor(p + 0.5)), ivec3(0), ivec3(u_dims) - 1);
    return to_data(texelFetch(u_volume, i, 0).r);
}

// Exact trilinear values (value_trilinear): the corner texture's trapezoidal composites, and the pre-
// integrated composite of 8-bit data (EXACT_VALUES; from the corner texture when bound, else 8 fetches).
#define VALUE_CORNERS (GRADIENT_CORNERS && !PREINTEGRATION && INTERPOLATION == INTERP_LINEAR)
#define VALUE_EXACT (VALUE_CORNERS || (PREINTEGRATION && EXACT_VALUES && INTERPOLATION == INTERP_LINEAR))

#if GRADIENT_CORNERS
// The corner texture (server/render/textures.py): texel (i, j, k) holds the volume's texels (i, j, k),
// (i+1, j, k), (i, j+1, k), (i+1, j+1, k) as RGBA, so a cell's 8 samples come in 2 fetches.
uniform sampler3D u_corners;
#endif

// The cell of p, floor(p) clamped to the last one (every axis has at least 2 samples), f the position
// inside it, and its 8 stored texels, fetched exactly: z0 = (c000, c100, c010, c110), z1 = (c001, c101,
// c011, c111). GRADIENT_CORNERS: 2 fetches of the corner texture, else 8 of the volume; the same numbers.
void cell_samples(vec3 p, out vec3 f, out vec4 z0, out vec4 z1) {
    vec3 q = clamp(p, vec3(0.0), u_dims - 1.0);
    ivec3 i = min(ivec3(floor(q)), ivec3(u_dims) - 2);
    f = q - vec3(i);
#if GRADIENT_CORNERS
    z0 = texelFetch(u_corners, i, 0);
    z1 = texelFetch(u_corners, i + ivec3(0, 0, 1), 0);
#else
    z0 = vec4(texelFetch(u_volume, i, 0).r, texelFetch(u_volume, i + ivec3(1, 0, 0), 0).r,
              texelFetch(u_volume, i + ivec3(0, 1, 0), 0).r, texelFetch(u_volume, i + ivec3(1, 1, 0), 0).r);
    z1 = vec4(texelFetch(u_volume, i + ivec3(0, 0, 1), 0).r, texelFetch(u_volume, i + ivec3(1, 0, 1), 0).r,
              texelFetch(u_volume, i + ivec3(0, 1, 1), 0).r, texelFetch(u_volume, i + ivec3(1, 1, 1), 0).r);
#endif
}

// The exact trilinear interpolant of a cell's samples (texel units): along x, then y, then z.
float trilinear(vec3 f, vec4 z0, vec4 z1) {
    vec4 x = mix(vec4(z0.xz, z1.xz), vec4(z0.yw, z1.yw), f.x);  // (c.00, c.10, c.01, c.11)
    vec2 y = mix(x.xz, x.yw, f.y);                               // (c..0, c..1)
    return mix(y.x, y.y, f.z);
}

float value_trilinear(vec3 p) {
    vec3 f;
    vec4 z0, z1;
    cell_samples(p, f, z0, z1);
    return to_data(trilinear(f, z0, z1));
}

float sample_value(vec3 p) {
#if INTERPOLATION == INTERP_NEAREST
    return value_nearest(p);
#elif VALUE_EXACT
    return value_trilinear(p);
#else
    return value_linear(p);
#endif
}

#if SHADING || GRADIENT_OPACITY
// The gradient of the trilinear reconstruction itself: the exact derivative of the interpolant in the
// cell floor(p) (clamped to the last cell, so it is one-sided on the domain's faces), from the cell's 8
// samples fetched exactly (no filtering error). The result is the world gradient times u_value_norm (a
// power of two ~ 1 / max|v|): only its direction and the vanishing test are used, and differences of
// values near the float32 limit would overflow unscaled.
// GRADIENT_CORNERS: the same 8 numbers from 2 fetches of the corner texture instead of 8 (identical
// gradients, less time on llvmpipe).
vec3 gradient_world(vec3 p) {
    vec3 f;
    vec4 z0, z1;
    cell_samples(p, f, z0, z1);
    float c000 = z0.x, c100 = z0.y, c010 = z0.z, c110 = z0.w;
    float c001 = z1.x, c101 = z1.y, c011 = z1.z, c111 = z1.w;
    vec3 g = vec3(
        mix(mix(c100 - c000, c110 - c010, f.y), mix(c101 - c001, c111 - c011, f.y), f.z),
        mix(mix(c010 - c000, c110 - c100, f.x), mix(c011 - c001, c111 - c101, f.x), f.z),
        mix(mix(c001 - c000, c101 - c100, f.x), mix(c011 - c010, c111 - c110, f.x), f.y));
    return u_gradient_to_world * (g * u_gradient_scale);
}
#endif
