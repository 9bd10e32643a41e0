#version 330 core
// Ray casting of a volume, one fragment per pixel: the fragment entry point of the march
// (common/march.glsl holds the march; raycast.comp is the compute-shader entry point of the same march).
// The pixel is the fragment's window position; the colour goes to the float framebuffer, which the host
// reads back (rows bottom-up).
//
// REFINE (error_target with fewer rays than pixels; the binding's refine pass): the coarse frame is drawn
// first (the same program, fewer rays); this pass then interpolates it bilinearly where its four texels
// around the pixel agree within u_refine_threshold in every channel, and marches the pixel's own ray
// where they do not (edges, fine detail): image-space adaptivity.
#ifndef REFINE
#define REFINE 0
#endif
// A pixel of one ray that misses is discarded, its pixel left as the host cleared the target: the
// background, alpha 0 (what the march returns for it). For a SIMD group whose pixels all discard,
// llvmpipe then skips much of the march it would otherwise run under an empty mask (common/march.glsl).
#define MISS_EXIT if (u_spp == 1) discard
#include "common/march.glsl"

#if REFINE
uniform sampler2D u_coarse;        // the coarse frame: RGBA32F, linear filter, clamp to edge
uniform vec2 u_coarse_size;        // its (width, height)
uniform float u_refine_threshold;  // max - min of a channel over the four texels above which we march
#endif

#if !REFINE
// where the frame's pixel (0, 0) sits in its target: llvmpipe draws a frame centred on a corner of its
// 64x64 tiles, so their threads share the work (server/render/centre.py); (0, 0) elsewhere
uniform vec2 u_origin;
#endif

out vec4 f_color;

void main() {
#if REFINE
    vec2 uv = gl_FragCoord.xy / u_resolution;  // pixel centres aligned, as the upscaler (upscale.frag)
    vec2 c = uv * u_coarse_size - 0.5;
    ivec2 top = ivec2(u_coarse_size) - 1;
    ivec2 i0 = clamp(ivec2(floor(c)), ivec2(0), top);
    ivec2 i1 = clamp(ivec2(floor(c)) + 1, ivec2(0), top);
    vec4 a = texelFetch(u_coarse, i0, 0);
    vec4 b = texelFetch(u_coarse, ivec2(i1.x, i0.y), 0);
    vec4 d = texelFetch(u_coarse, ivec2(i0.x, i1.y), 0);
    vec4 e = texelFetch(u_coarse, i1, 0);
    vec4 spread = max(max(a, b), max(d, e)) - min(min(a, b), min(d, e));
    if (all(lessThanEqual(spread, vec4(u_refine_threshold)))) {
        f_color = texture(u_coarse, uv);
        return;
    }
#endif
#if REFINE
    f_color = march_pixel(floor(gl_FragCoord.xy));
#else
    f_color = march_pixel(floor(gl_FragCoord.xy) - u_origin);
#endif
}
