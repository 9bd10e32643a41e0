// A segmentation drawn with the volume (LABELS 1, compiled in only for scenes with `labels`).
//
// The label at a point is the label volume's NEAREST sample (floor(q + 0.5) in ITS index space q, reached
// from the rendered volume's index space by the affine map u_to_label_*), and label 0 outside its box.
// The host has turned the label volume into a segment-index texture for the scene's list of segments
// (server/render/textures.py): 0 where the label is not listed (the TF applies), s + 1 for segment s,
// whose look (rgb, opacity) is row s + 1 of u_segments. A segment of opacity 0 is a mask: composite sees
// zero extinction there, the other modes skip masked samples (modes/*.glsl, `sample_masked`). Where the
// domain changes between two samples the boundary is only known to a sample distance (the reference
// finds it exactly); the isosurface bisects it.
#if LABELS
uniform sampler3D u_segment_index;  // R8 / R16 normalised: texel * u_index_scale = 1 + segment, 0: none
uniform sampler2D u_segments;       // (S + 1) x 1 RGBA32F, row s + 1 = (colour, opacity) of segment s
uniform mat3 u_to_label_m;          // label index = u_to_label_m * p + u_to_label_b
uniform vec3 u_to_label_b;
uniform vec3 u_label_dims;
uniform float u_index_scale;
uniform int u_outside_segment;      // 1 + the segment of label 0 (listed), else 0

int segment_at(vec3 p) {
    vec3 q = u_to_label_m * p + u_to_label_b;
    bool outside = any(lessThan(q, vec3(-1e-4))) || any(greaterThan(q, u_label_dims - 1.0 + 1e-4));
    if (outside) return u_outside_segment;
    ivec3 i = clamp(ivec3(floor(q + 0.5)), ivec3(0), ivec3(u_label_dims) - 1);
    return int(texelFetch(u_segment_index, i, 0).r * u_index_scale + 0.5);
}

vec4 segment_look(int s) {
    return texelFetch(u_segments, ivec2(s, 0), 0);
}

bool sample_masked(vec3 p) {
    int s = segment_at(p);
    return s > 0 && segment_look(s).a <= 0.0;
}
#else
bool sample_masked(vec3 p) { return false; }
#endif
