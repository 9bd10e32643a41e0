#version 330 core
// A texelFetch copy of a sub-rectangle (server/render/centre.py): the frame a ray caster drew at an offset
// in a larger target, moved to (0, 0) of the frame's own target. The values are copied exactly.
uniform sampler2D u_source;  // RGBA32F
uniform ivec2 u_from;        // where the frame's pixel (0, 0) sits in u_source
out vec4 f_color;

void main() {
    f_color = texelFetch(u_source, ivec2(gl_FragCoord.xy) + u_from, 0);
}
