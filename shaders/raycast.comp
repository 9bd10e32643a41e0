#version 430 core
// Ray casting of a volume, one compute invocation per pixel: the compute entry point of the march
// (common/march.glsl; raycast.frag is the fragment entry point of the same march, and the two agree
// within 1e-6, tests/gl/test_march_paths.py). For GPUs whose raster pipeline is the bottleneck: on the
// datacentre cards voxcast is lent (H100 / H200), one measured shader ran 30x slower as a fragment
// shader than as a compute shader. Chosen per host by VOXCAST_MARCH (server/config.py). The renderer
// clears the image to the background (alpha 0) and dispatches work groups over the binding's rectangle
// only, [u_rect_lo, u_rect_hi) in window pixels: no ray outside it can meet the box that can change a
// pixel (binding._frame_rect; the fragment path scissors its draw to the same rectangle).
//
// Work group 8 x 8: 64 invocations = two 32-wide NVIDIA warps (one 64-wide AMD wave), within every
// implementation's minimum of 1024; square, so the rays of a group are neighbours in both directions and
// take similar paths (the same bricks skipped, similar early termination), which keeps a warp's lanes
// busy together; a 64 x 1 row would span a wider, less coherent strip of the image.
//
// The pixel is the invocation's (x, y) = GL window coordinates (row 0 at the BOTTOM, as the fragment
// path's framebuffer), the colour goes to an RGBA32F image that the host reads back (or upscales) exactly
// as it reads the fragment path's framebuffer. Invocations past the rectangle's edge store nothing.
layout(local_size_x = 8, local_size_y = 8) in;

#include "common/march.glsl"

layout(rgba32f, binding = 0) uniform writeonly image2D u_frame;  // binding.FRAME_IMAGE_UNIT
uniform ivec2 u_rect_lo;  // the first pixel the dispatch marches (GL window coordinates) ...
uniform ivec2 u_rect_hi;  // ... and the end of its columns and rows (exclusive)

void main() {
    ivec2 px = u_rect_lo + ivec2(gl_GlobalInvocationID.xy);
    if (px.x >= u_rect_hi.x || px.y >= u_rect_hi.y) return;
    imageStore(u_frame, px, march_pixel(vec2(px)));
}
