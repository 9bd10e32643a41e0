#version 330 core
// Interactive quality's server-side upscale: the low-resolution frame (u_frame, RGBA32F, GL_LINEAR, clamp
// to edge) resampled bilinearly to the output size with pixel centres aligned, i.e. output pixel centre
// (c + 0.5) / W maps to the same fraction of the low-resolution frame. Both frames are bottom-up (GL).
uniform sampler2D u_frame;
uniform vec2 u_out;  // output (width, height)
out vec4 f_color;

void main() {
    f_color = texture(u_frame, gl_FragCoord.xy / u_out);
}
