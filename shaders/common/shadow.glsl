// Shadows of the v2 directional light (SHADOWS 1, compiled in only for scenes with `light.shadows`): the
// light's transmittance T_L at a shaded point p, which multiplies the diffuse and specular terms
// (common/transfer.glsl's lighting, which forward-declares light_transmittance; this file comes after
// common/bricks.glsl, whose grids it reads; the ambient term is not shadowed).
//   composite: a shadow ray from p towards L (u_light_dir: the index-space displacement per world unit)
//   through the domain (the box, or the clip region under CLIP), marched at u_shadow_step with the
//   trapezoidal rule on the scene's own extinction (material(): the TF, gradient opacity, segments; masks
//   are zero extinction), T_L = exp(-tau); it stops once T_L < SHADOW_DONE.
//   isosurface: 0 when the half-line meets a sample with v >= iso_value (not masked) in the domain, else
//   1; a point whose value grows towards L (dot(grad v, L) > 0) shadows itself at once.
// Empty space (SKIP): the shadow ray uses the primary's brick grids the way the primary march does
// (common/bricks.glsl): it ends at the first sample past the box of the visible bricks (nothing beyond
// has extinction, or reaches the level) and jumps, once per chunk of u_shadow_skip_every samples, over
// samples lying in skippable bricks (composite: TF-transparent, the same occupancy grid, segments
// included; isosurface: below the level), staying on its own sample grid: T_L equals the full march's
// (tests/gl/test_shadows.py). Cost and error against the float64 reference: docs/performance.md and
// docs/accuracy.md.
#if SHADOWS && LIGHT_VOLUME
// The light-transmittance volume (shaders/lightvol.comp built it, with this frame's defines but
// LIGHT_VOLUME 0): node k at index point k / u_lv_factor; one trilinear fetch replaces the
// shadow ray. Composite only (binding.light_volume_applies).
uniform sampler3D u_light_volume;
uniform float u_lv_factor;
uniform vec3 u_lv_inv_size;  // 1 / texels per axis

float light_transmittance(vec3 p, vec3 g) {
    return texture(u_light_volume, (p * u_lv_factor + 0.5) * u_lv_inv_size).r;
}
#elif SHADOWS
uniform vec3 u_light_dir;      // index-space displacement per WORLD unit along L (from p towards the light)
uniform float u_shadow_step;   // world
#if SKIP
uniform int u_shadow_skip_every;  // shadow samples between brick tests
#endif

vec2 shadow_span(vec3 p) {
    Ray r = Ray(p, u_light_dir);
#if CLIP
    return clip_span(r);
#else
    return ray_box(r, vec3(0.0), u_dims - 1.0);
#endif
}

#if SKIP
bool shadow_brick_skippable(ivec3 b) {
#if MODE == MODE_ISOSURFACE
    return texelFetch(u_brick_range, b, 0).g + u_brick_margin < u_iso_value;
#else
    return texelFetch(u_brick_occupancy, b, 0).r < 0.5;
#endif
}

// skip_to of common/bricks.glsl on the shadow ray's grid t0 + k step (n: the last sample, at
// t1): the shadow march has just taken sample k at t; returns L >= k such that samples k + 1 .. L - 1
// lie in skippable bricks (L too, or L = n), or k when the brick of sample k is not skippable.
int shadow_skip_to(Ray r, vec3 inv_dir, float t0, float t1, float step, float t, int k, int n) {
    int j = k;
    for (;;) {
        ivec3 b = brick_of(r.origin + t * r.dir);
        if (!shadow_brick_skippable(b)) return max(j - 1, k);
        if (j == n) return n;
        float jf = floor((min(brick_exit(r, inv_dir, b), t1) - t0) / step - 0.01) + 1.0;
        j = min(max(int(jf), j + 1), n);
        t = j == n ? t1 : t0 + float(j) * step;
    }
}
#endif

// The shadow ray's state: the previous sample (parameter, extinction) and the optical depth so far.
struct ShadowRay {
    float ta;
    float sa;
    float tau;
};

#if MODE == MODE_ISOSURFACE
bool shadow_begin(inout ShadowRay s, vec3 q) { return true; }

// false: the half-line is blocked (a sample at or above the level)
bool shadow_sample(inout ShadowRay s, vec3 q, float tb) {
    return !(sample_value(q) >= u_iso_value && !sample_masked(q));
}

float shadow_end(ShadowRay s) { return 1.0; }
#else
bool shadow_begin(inout ShadowRay s, vec3 q) {
    s.sa = extinction(material(q, sample_value(q)).a);
    return true;
}

// false: T_L is below SHADOW_DONE already
bool shadow_sample(inout ShadowRay s, vec3 q, float tb) {
    float sb = extinction(material(q, sample_value(q)).a);
    s.tau += 0.5 * (min(s.sa, SIGMA_OPAQUE) + min(sb, SIGMA_OPAQUE)) * (tb - s.ta);
    s.sa = sb;
    s.ta = tb;
    return s.tau <= SHADOW_DONE_TAU;
}

float shadow_end(ShadowRay s) { return exp(-s.tau); }
#endif

// llvmpipe ends every loop of a fragment once all of them together have run 65535 iterations (Mesa's
// LP_MAX_TGSI_LOOP_ITERATIONS, shared by every loop of a shader), silently: a primary march whose shadow
// rays used the budget up stopped early, with a wrong ALPHA (the MRI: up to 0.5 off). So a shadow ray
// takes SHADOW_UNROLL samples per loop iteration (a constant inner loop the compiler unrolls) and at most
// u_shadow_max_samples samples: a ray longer than u_shadow_max_samples * u_shadow_step marches at the
// coarser step that fits (the host sizes it from the primary's samples per ray and samples_per_pixel,
// server/render/plan.py, shadow_sample_cap). The samples it takes stay on its own grid t0 + k step.
#define SHADOW_UNROLL 4
uniform int u_shadow_max_samples;

float light_transmittance(vec3 p, vec3 g) {
#if MODE == MODE_ISOSURFACE
    if (dot(g, u_light) > 0.0) return 0.0;  // the level lies straight towards the light
#endif
    Ray r = Ray(p, u_light_dir);
    vec2 span = shadow_span(p);
    if (!(span.x < span.y)) return 1.0;
    float t0 = span.x;
    float t1 = span.y;
    float step = max(u_shadow_step, (t1 - t0) / float(u_shadow_max_samples));
    int n = min(int(ceil((t1 - t0) / step)), u_max_steps);
    ShadowRay s = ShadowRay(t0, 0.0, 0.0);
#if MODE != MODE_ISOSURFACE
    shadow_begin(s, p + t0 * r.dir);  // the isosurface's march starts past its hit: sample 1
#endif
    bool lit = true;  // false once the march is blocked
#if SKIP
    vec2 vis = ray_box(r, u_visible_lo, u_visible_hi);
    int stop = vis.x > vis.y ? 0 : min(n, int(ceil((vis.y - t0) / step + 0.01)));
    vec3 inv_dir = inverse_dir(r);
    int k = 0;  // the last sample taken
    while (lit && k < stop) {
        int next = min(max(shadow_skip_to(r, inv_dir, t0, t1, step, s.ta, k, n), k + 1), stop);
        int last = min(next + u_shadow_skip_every - 1, stop);
        for (k = next; lit && k <= last; k += SHADOW_UNROLL) {
            for (int u = 0; u < SHADOW_UNROLL; ++u) {
                int j = k + u;
                float tb = j == n ? t1 : t0 + float(j) * step;
                if (lit && j <= last) lit = shadow_sample(s, p + tb * r.dir, tb);
            }
        }
        k = min(k, last + 1) - 1;  // the last sample taken (or the one that blocked the light)
    }
#else
    for (int k = 1; lit && k <= n; k += SHADOW_UNROLL) {
        for (int u = 0; u < SHADOW_UNROLL; ++u) {
            int j = k + u;
            float tb = j == n ? t1 : t0 + float(j) * step;
            if (lit && j <= n) lit = shadow_sample(s, p + tb * r.dir, tb);
        }
    }
#endif
    return lit ? shadow_end(s) : 0.0;
}
#endif
