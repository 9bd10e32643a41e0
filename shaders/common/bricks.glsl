// Empty-space skipping over a brick grid (server/render/bricks.py builds the grids).
//
// Bricks: BRICK cells per axis; brick b covers the closed INDEX-space region [b s, min((b + 1) s, n - 1)]
// (s = u_brick_size), so neighbours share their boundary samples and a brick's value range bounds the
// reconstruction (trilinear or nearest) at every point of it. A mode says which bricks it may jump over
// given its ray state (brick_skippable); the march (common/march.glsl) only ever skips SAMPLES lying in such
// bricks, on its own sample grid t0 + k u_step, so the samples it does take are exactly the ones the full
// march takes and a skipped sample is one that would have changed nothing:
//   composite   the TF gives alpha = 0 on the brick's range (per-TF occupancy grid): sigma = 0 there, so
//               every segment between two such samples adds nothing (trapezoid and pre-integrated alike:
//               the ranges of a run of touching bricks overlap, so the values between two samples of the
//               run all lie where the TF is 0)
//   MIP / MinIP the brick's max <= m (min >= m) and the sample after the extreme is already taken
//               (s.need_after false): no sample in it is better than the current extreme, and the
//               refinement's neighbours stay the taken samples
//   isosurface  the brick's max < iso value: no sample in it is at or above the level
//   average     never (every sample counts); SKIP is off
// With LABELS, composite's occupancy grid is the scene's (the segments' looks and masks folded in by the
// host, server/render/label_bricks.py), and MIP / MinIP / isosurface also skip a brick whose points all
// read masked labels (u_brick_masked): its samples are outside the domain, which those modes pass over
// (a masked sample only moves the ray's "last sample"; the sample the march lands on is in such a brick
// too, so the state after it is the full march's).
// Reads RayState fields of the modes (s.m, s.need_after of modes/extremum.glsl): the coupling is stated
// here once.
#if MODE == MODE_AVERAGE
#undef SKIP
#define SKIP 0
#endif
// UNMASKED_CHUNKS (MIP / MinIP / isosurface with LABELS): chunks of the march that no mask can reach
// skip the per-sample mask test (common/march.glsl, chunk_unmasked), from each brick's distance to the
// nearest brick that can read a mask.
#if SKIP && LABELS && (MODE == MODE_MIP || MODE == MODE_MINIP || MODE == MODE_ISOSURFACE)
#define UNMASKED_CHUNKS 1
#else
#define UNMASKED_CHUNKS 0
#endif
#if !SKIP
#undef ADAPTIVE
#define ADAPTIVE 0  // per-brick steps ride on the brick grid
#endif

#if SKIP
uniform sampler3D u_brick_occupancy;  // composite: R8, 1 where the TF can make a value of the brick visible
uniform sampler3D u_brick_range;      // RG32F (min, max) of the brick's samples (exact, bricks.py)
uniform float u_brick_margin;         // float32 rounding slack of sampled values (isosurface test)
uniform vec3 u_brick_dims;            // bricks per axis
uniform float u_brick_size;           // cells per brick edge
uniform vec3 u_visible_lo;            // index-space box holding every brick that is not skippable
uniform vec3 u_visible_hi;            // whatever the ray state (lo > hi: none); the domain for MIP / MinIP
uniform int u_skip_every;             // samples between brick tests (host: a fraction of a brick)
#if ADAPTIVE
uniform usampler3D u_step_levels;     // R8UI: brick b is marched with the step u_step 2^level (error_target)
uniform int u_chunk;                  // base samples per chunk: a power of two, <= one brick's length
#endif
#if LABELS && MODE != MODE_COMPOSITE
// RG8: R 1 where every label the brick's points can read is a mask; G the distance in bricks (Chebyshev,
// / 255) to the nearest brick where some point can read a mask (label_bricks.mask_distance)
uniform sampler3D u_brick_masked;

bool brick_masked(ivec3 b) {
    return texelFetch(u_brick_masked, b, 0).r > 0.5;
}

float brick_mask_distance(ivec3 b) {
    return floor(texelFetch(u_brick_masked, b, 0).g * 255.0 + 0.5);
}
#else
bool brick_masked(ivec3 b) { return false; }
#endif

ivec3 brick_of(vec3 p) {
    return clamp(ivec3(floor(p / u_brick_size)), ivec3(0), ivec3(u_brick_dims) - 1);
}

// WORLD parameter where the ray leaves brick b (slab method on the brick's box, far planes only).
// inv_dir: 1 / r.dir per axis, 3e38 where the ray runs parallel (|dir| < 1e-12) to that axis.
float brick_exit(Ray r, vec3 inv_dir, ivec3 b) {
    vec3 lo = vec3(b) * u_brick_size;
    vec3 hi = min(lo + u_brick_size, u_dims - 1.0);
    vec3 far = mix(lo, hi, greaterThan(r.dir, vec3(0.0)));
    vec3 t = mix((far - r.origin) * inv_dir, vec3(3.0e38), lessThan(abs(r.dir), vec3(1e-12)));
    return min(t.x, min(t.y, t.z));
}

vec3 inverse_dir(Ray r) {
    return mix(1.0 / r.dir, vec3(3.0e38), lessThan(abs(r.dir), vec3(1e-12)));
}

bool brick_skippable(RayState s, ivec3 b) {
#if MODE == MODE_COMPOSITE
    return texelFetch(u_brick_occupancy, b, 0).r < 0.5;
#elif MODE == MODE_MIP
    return !s.need_after && (texelFetch(u_brick_range, b, 0).g <= s.m || brick_masked(b));
#elif MODE == MODE_MINIP
    return !s.need_after && (texelFetch(u_brick_range, b, 0).r >= s.m || brick_masked(b));
#elif MODE == MODE_ISOSURFACE
    return texelFetch(u_brick_range, b, 0).g + u_brick_margin < u_iso_value || brick_masked(b);
#else
    return false;
#endif
}

// The march has just taken sample k (at WORLD parameter t; n is the last sample, at t1). Returns k when
// nothing can be skipped (the march takes k + 1 next), else L > k such that samples k + 1 .. L - 1 all
// lie in skippable bricks and change nothing; the march takes sample L next (also in a skippable brick,
// or the exit sample n), its segment spanning the skipped ones. A run of skippable
// bricks costs one test per brick. Samples are placed 1/100 step inside a brick's exit, covering float32
// rounding of positions.
int skip_to(Ray r, vec3 inv_dir, RayState s, float t0, float t1, float t, int k, int n) {
    int j = k;
    for (;;) {
        ivec3 b = brick_of(r.origin + t * r.dir);
        if (!brick_skippable(s, b)) return max(j - 1, k);
        if (j == n) return n;
        float jf = floor((min(brick_exit(r, inv_dir, b), t1) - t0) / u_step - 0.01) + 1.0;
        j = min(max(int(jf), j + 1), n);
        t = j == n ? t1 : t0 + float(j) * u_step;
    }
}
#endif
