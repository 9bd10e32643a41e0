#version 330 core
// Ray casting of a volume, one fragment per pixel: the fragment entry point of the march
// (common/march.glsl holds the march; raycast.comp is the compute-shader entry point of the same march).
// The pixel is the fragment's window position; the colour goes to the float framebuffer, which the host
// reads back (rows bottom-up).
#include "common/march.glsl"

out vec4 f_color;

void main() {
    f_color = march_pixel(floor(gl_FragCoord.xy));
}
