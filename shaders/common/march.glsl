// The ray march of one pixel: the skeleton every mode shares, and everything per-pixel. Included by the
// entry points (raycast.frag: one fragment per pixel; raycast.comp: one compute invocation per pixel),
// which only say WHICH pixel and where its colour goes: `vec4 march_pixel(vec2 px)` takes the pixel's
// GL window coordinates (column, row from the BOTTOM; integers, as floor(gl_FragCoord.xy) gives them)
// and returns its linear RGB + alpha. Nothing here may read a stage's built-ins (gl_FragCoord, derivatives,
// gl_GlobalInvocationID): both stages must run the same arithmetic on the same inputs, so that their
// frames agree (tests/gl/test_march_paths.py).
//
// Technique: each pixel casts samples_per_pixel rays (the contract's camera; offsets from the host) and
// averages them. A ray is clipped to the domain, the closed box [0, n-1] in INDEX space (samples at
// vertices), starting at the eye when it is inside. It is marched in index space with WORLD-length
// parameters: samples at t_enter + k * sample_distance and at t_exit, so the last segment is shorter and
// the modes integrate it with its true length. The mode's hooks (modes/hooks.glsl) see every sample and
// decide the pixel; opacity correction, compositing and early termination live there once per mode.
//
// Empty-space skipping (SKIP, on by default; common/bricks.glsl): after each sample the march may jump
// over samples that lie in bricks the mode can skip (TF-transparent for composite, unable to beat the
// extreme for MIP / MinIP, below the level for the isosurface), staying on its sample grid, so the frame
// equals the full march's (tests/gl/test_skipping.py). This also gives tight ray bounds: the empty space
// before the first and after the last visible brick costs one brick test per brick, not a sample per step.
// Inside visible bricks every sample goes to the mode: a value-based skip there (a nested loop past
// TF-transparent samples, shaded composite) was measured 5-20 % SLOWER on llvmpipe once bricks skip the
// empty space (docs/performance.md), and a transparent sample already skips its gradient per SIMD group.
// ADAPTIVE (error_target): each brick is marched with its own step, u_step times a power of two.
//
// Defaults below let an entry file compile alone; the loader sets them per variant
// (server/render/binding.py).
#ifndef MISS_EXIT
// What the entry point does where a ray's pixel is known to be the background, (u_background, 0), before
// cast_ray returns that: nothing by default. The fragment entry (raycast.frag) discards the pixel, after
// which llvmpipe skips much of the rest for a SIMD group whose rays all miss (measured: a frame of misses
// 0.50-0.71x its cost before; not all of it: that is what the renderer's scissor is for). Without it the
// group runs the whole march once under an empty mask (the code after a divergent return is masked, not skipped): a 512x512
// frame whose every ray missed cost 0.23-0.52x of the scene's goal frame (docs/performance.md).
#define MISS_EXIT
#endif
#ifndef MODE
#define MODE MODE_COMPOSITE
#endif
#ifndef MODEL
#define MODEL MODEL_EMISSION_ABSORPTION
#endif
#ifndef INTERPOLATION
#define INTERPOLATION INTERP_LINEAR
#endif
#ifndef SHADING
#define SHADING 0
#endif
#ifndef SKIP
#define SKIP 1
#endif
#ifndef LIGHT
#define LIGHT 0  // 1: a v2 directional light (H differs from L), common/transfer.glsl
#endif
#ifndef SHADOWS
#define SHADOWS 0  // 1: the light's transmittance scales diffuse and specular (common/shadow.glsl)
#endif
#ifndef LIGHT_VOLUME
#define LIGHT_VOLUME 0  // 1 (with SHADOWS): T_L from the light-transmittance volume (shaders/lightvol.comp)
#endif
#ifndef GRADIENT_CORNERS
#define GRADIENT_CORNERS 0  // 1: read the corner texture (the renderer's choice), common/volume.glsl
#endif
#ifndef EXACT_VALUES
#define EXACT_VALUES 0  // 1: 8-bit data, exact trilinear values (isosurface, pre-integrated composite)
#endif
#ifndef PREINTEGRATION
#define PREINTEGRATION 0  // 1: composite's pre-integrated segments (modes/composite.glsl)
#endif
#ifndef CLIP
#define CLIP 0  // 1: the v2 crop box and clip planes (common/clip.glsl)
#endif
#ifndef LABELS
#define LABELS 0  // 1: a segmentation: segment looks and masks (common/labels.glsl)
#endif
#ifndef ADAPTIVE
#define ADAPTIVE 0  // 1: per-brick steps (error_target): the step-level grid u_step_levels (common/bricks.glsl)
#endif
#ifndef GRADIENT_OPACITY
#define GRADIENT_OPACITY 0  // 1: composite's alpha times G(|grad v|) (common/material.glsl)
#endif

#include "common/defines.glsl"
#include "common/uniforms.glsl"
#include "common/camera.glsl"
#include "common/box.glsl"
#include "common/clip.glsl"
#include "common/volume.glsl"
#include "common/transfer.glsl"
#include "common/labels.glsl"
#include "common/material.glsl"
#include "modes/hooks.glsl"
#include "common/bricks.glsl"
#include "common/shadow.glsl"

float next_t(float t0, int k, int n, float t1) {
    return min(t0 + float(k) * u_step, t1);  // k = n: t1 (n = ceil((t1 - t0) / u_step)); one min, no select
}

// Jitter (composite; u_jitter = 0 turns it off): the sample grid of a ray starts jitter * u_step before
// its entry, so the first segment is shorter by that fraction (the mode integrates its true length) and
// the grid's iso-distance surfaces (wood-grain rings) become noise. jitter is interleaved gradient noise
// of the pixel (Jimenez 2014), decorrelated per ray of the pixel by the golden ratio: deterministic, so
// the same request gives the same bytes.
uniform float u_jitter;

float ray_jitter(vec2 px, int i) {
    float ign = fract(52.9829189 * fract(dot(px, vec2(0.06711056, 0.00583715))));
    return u_jitter * fract(ign + 0.6180339887 * float(i));
}

// Takes sample k (k <= n): fetches it and hands it to the mode. ta: the previous taken sample's
// parameter (updated). False: the mode ended the march.
bool take_sample(inout RayState s, Ray r, float t0, float t1, int n, int k, inout float ta) {
    float tb = next_t(t0, k, n, t1);
    vec3 p = r.origin + tb * r.dir;
    float v = sample_value(p);
    bool go_on = mode_segment(s, v, p, tb - ta);
    ta = tb;
    return go_on;
}

#if UNMASKED_CHUNKS
// take_sample for a sample no mask can reach, the ray state inside the domain (mode_in_domain): the
// mode's hook without its mask test, which is what mode_segment does there.
bool take_sample_unmasked(inout RayState s, Ray r, float t0, float t1, int n, int k, inout float ta) {
    float tb = next_t(t0, k, n, t1);
    vec3 p = r.origin + tb * r.dir;
    float v = sample_value(p);
    bool go_on = mode_segment_unmasked(s, v, p, tb - ta);
    ta = tb;
    return go_on;
}

// Whether no sample a..b (a <= b) of the ray can read a mask. The samples lie in the box of the two
// (1e-3 of slack for float32 positions), so in the bricks that box overlaps; those are within R bricks
// (per axis) of m, the brick of its centre, and none of them can read a mask when m is farther than R
// from every brick that can (u_brick_masked's distance, label_bricks.mask_distance). A chunk inside one
// brick needs only that brick to be free of masks (R = 0).
bool chunk_unmasked(Ray r, float t0, float t1, int n, int a, int b) {
    vec3 pa = r.origin + next_t(t0, a, n, t1) * r.dir;
    vec3 pb = r.origin + next_t(t0, b, n, t1) * r.dir;
    ivec3 lo = brick_of(min(pa, pb) - 1e-3);
    ivec3 hi = brick_of(max(pa, pb) + 1e-3);
    ivec3 m = brick_of(0.5 * (pa + pb));
    ivec3 reach = max(m - lo, hi - m);
    return brick_mask_distance(m) > float(max(reach.x, max(reach.y, reach.z)));
}
#endif

vec4 cast_ray(Ray r, float jitter) {
#if CLIP
    vec2 span = clip_span(r);
    bool missed = !(span.x < span.y);  // no length inside the clip region
#else
    vec2 span = ray_box(r, vec3(0.0), u_dims - 1.0);
    bool missed = span.x > span.y;  // misses the domain
#endif
    if (missed) {
        MISS_EXIT;
        return vec4(u_background, 0.0);
    }
#if SKIP
    vec3 inv_dir = inverse_dir(r);
    vec2 vis = ray_box(r, u_visible_lo, u_visible_hi);  // the bricks that can ever matter (tight bounds)
#if MODE == MODE_COMPOSITE
    if (vis.x > vis.y) {  // no brick the TF can make visible: no sample, the pixel is the background
        MISS_EXIT;
        return vec4(u_background, 0.0);
    }
#endif
#endif
    float te = span.x;                // the entry (mode_begin's sample)
    float t0 = te - jitter * u_step;  // the sample grid's origin: samples at t0 + k u_step (k >= 1), t1
    float t1 = span.y;
    RayState s;
    if (mode_begin(s, sample_value(r.origin + te * r.dir), r.origin + te * r.dir)) {
        int n = min(int(ceil((t1 - t0) / u_step)), u_max_steps);
        float ta = te;
#if SKIP
        // Chunks of u_skip_every samples, each after one brick test. llvmpipe runs every statement of
        // a loop body for the whole SIMD group (masked lanes included), so the test must not sit in
        // the per-sample loop: here it costs its group once per chunk, wherever the lanes are.
        // Tight bounds: nothing outside the box of the bricks that can ever matter (u_visible_lo/hi)
        // changes the pixel, so the march starts at the last sample before it and stops at the first
        // sample after it; a ray that misses it takes no sample at all.
        int k = 0;  // the last sample taken
        int stop = vis.x > vis.y ? 0 : min(n, int(ceil((vis.y - t0) / u_step + 0.01)));
        int jump = vis.x > vis.y ? 0 : clamp(int(floor((vis.x - t0) / u_step - 0.01)), 0, stop);
        bool go_on = true;
        while (go_on && k < stop) {
            int next = max(max(skip_to(r, inv_dir, s, t0, t1, ta, k, n), k + 1), jump);
#if ADAPTIVE
            // Per-brick steps (error_target): chunks of u_chunk base samples (a power of two, at most one
            // brick's length), each marched with the step of the brick where it starts, on the multiples
            // of its stride (a power of two dividing u_chunk): the grids stay nested and neighbouring rays
            // take the same number of samples per chunk (llvmpipe's SIMD lanes stay in step; a chunk per
            // brick crossing cost 40-55 % more). A chunk reaches at most one brick further, and the
            // host's level grid is eroded over neighbours (server/core/adaptive.py).
            bool stepped = next == k + 1;  // nothing skipped: k is on the chunk grid, so on every stride
            ivec3 b = brick_of(r.origin + (stepped ? ta : next_t(t0, next, n, t1)) * r.dir);
            int stride = 1 << int(texelFetch(u_step_levels, b, 0).r);
            int end = min((next + u_chunk - 1) / u_chunk * u_chunk, stop);
            next = min(stepped ? k + stride : next, end);
            for (k = next;; k = min((k / stride + 1) * stride, end)) {
                if (!take_sample(s, r, t0, t1, n, k, ta)) {
                    go_on = false;
                    break;
                }
                if (k >= end) break;
            }
#else
            next = min(next, stop);
            int last = min(next + u_skip_every - 1, stop);
#if UNMASKED_CHUNKS
            // A chunk no mask can reach, entered from inside the domain, is marched without the mask
            // test (an affine map and two fetches per sample: the masked isosurface cost 1.76x the frame
            // with it everywhere). Two loops rather than a branch in one: llvmpipe runs both sides of a
            // divergent if for its whole SIMD group, but leaves a loop once no lane is left in it, so a
            // group wholly in unmasked chunks pays one masked iteration per chunk.
            bool unmasked = mode_in_domain(s) && chunk_unmasked(r, t0, t1, n, next, last);
            int last_unmasked = unmasked ? last : next - 1;
            int last_masked = unmasked ? next - 1 : last;
            for (int i = next; i <= last_unmasked; ++i) {
                k = i;
                if (!take_sample_unmasked(s, r, t0, t1, n, i, ta)) {
                    go_on = false;
                    break;
                }
            }
            for (int i = next; go_on && i <= last_masked; ++i) {
                k = i;  // the last sample taken
                if (!take_sample(s, r, t0, t1, n, i, ta)) {
                    go_on = false;
                    break;
                }
            }
#if MODE_PAUSES
            if (!go_on) go_on = mode_resume(s);  // once per chunk, not per sample (modes/isosurface.glsl)
#endif
#else
            for (k = next; k <= last; ++k) {
                if (!take_sample(s, r, t0, t1, n, k, ta)) {
                    go_on = false;
                    break;
                }
            }
            --k;  // the last sample taken
#endif
#endif
        }
#else
        for (int k = 1; k <= n; ++k) {
#if MODE_PAUSES
            if (!take_sample(s, r, t0, t1, n, k, ta) && !mode_resume(s)) break;
#else
            if (!take_sample(s, r, t0, t1, n, k, ta)) break;
#endif
        }
#endif
    }
    return mode_end(s, t1 - te);
}

// The pixel's samples_per_pixel rays (offsets from the host), averaged.
vec4 march_pixel(vec2 px) {
    vec4 sum = vec4(0.0);
    for (int i = 0; i < u_spp; ++i) {
        sum += cast_ray(pixel_ray(px, u_offsets[i]), ray_jitter(px, i));
    }
    return sum / float(u_spp);
}
