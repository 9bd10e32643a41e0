// Ray / box intersection: the slab method on the closed box [lo, hi] in index space (the domain is
// [0, n-1]; empty-space skipping also clips to the box of visible bricks). Returns the WORLD
// parameters (t_enter, t_exit) with t_enter clamped to 0 (a camera inside integrates from the eye);
// t_enter > t_exit means a miss. An axis the ray runs parallel to (|dir| < 1e-12) is either inside its
// slab for the whole ray or a miss; no division by zero.
vec2 ray_box(Ray r, vec3 lo, vec3 hi) {
    float t0 = 0.0;
    float t1 = 3.0e38;
    for (int a = 0; a < 3; ++a) {
        float o = r.origin[a];
        float d = r.dir[a];
        if (abs(d) < 1e-12) {
            if (o < lo[a] - 1e-5 || o > hi[a] + 1e-5) return vec2(1.0, 0.0);  // slack: float32 positions
        } else {
            float ta = (lo[a] - o) / d;
            float tb = (hi[a] - o) / d;
            t0 = max(t0, min(ta, tb));
            t1 = min(t1, max(ta, tb));
        }
    }
    return vec2(t0, t1);
}
