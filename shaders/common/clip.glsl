// The v2 clip region (CLIP 1, compiled in only for scenes with `crop` or `clip_planes`): the crop box
// and up to six half-spaces, intersected with the ray's INDEX-space parameters. The host turns each world
// plane (p - q) . n >= 0 into index space, dot(m, x) + c >= 0 with m = M^T n / |M^T n| (M the
// index-to-world matrix), and clamps the crop box into [0, n-1]. The region is convex, so a ray meets it
// in one interval: the march runs over exactly that interval (tight bounds for free), cut faces are its
// entry, and a ray whose part in the region has zero length misses. A ray parallel to a plane
// (|dot(m, dir)| < 1e-12) is kept or dropped whole.
#if CLIP
uniform vec3 u_crop_lo;          // index box of the crop (the volume's box [0, n-1] when not cropped)
uniform vec3 u_crop_hi;
uniform int u_clip_count;        // planes in use, 0..6
uniform vec4 u_clip_planes[6];   // index space: (m, c), kept where dot(m, x) + c >= 0

vec2 clip_span(Ray r) {
    vec2 span = ray_box(r, u_crop_lo, u_crop_hi);
    for (int i = 0; i < u_clip_count; ++i) {
        vec4 pl = u_clip_planes[i];
        float s0 = dot(pl.xyz, r.origin) + pl.w;
        float dn = dot(pl.xyz, r.dir);
        if (abs(dn) < 1e-12) {
            if (s0 < 0.0) return vec2(1.0, 0.0);
        } else if (dn > 0.0) {
            span.x = max(span.x, -s0 / dn);
        } else {
            span.y = min(span.y, -s0 / dn);
        }
    }
    return span;
}
#endif
