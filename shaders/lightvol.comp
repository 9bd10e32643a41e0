#version 430 core
// The light-transmittance volume (issue 19, Scene extension `shadow_method: "volume"`): T_L at the nodes
// of a grid u_lv_factor times as fine as the volume's per axis (node k at index point k / u_lv_factor),
// each by the same shadow march as a shadow ray (common/shadow.glsl's light_transmittance, so exact at
// the nodes up to the march's own error), stored into an R32F 3-D image. The shaded samples of a
// shadowed composite whose plan asks for it (LIGHT_VOLUME 1) then read T_L with one trilinear fetch of
// it instead of marching a shadow ray: the cost moves from every shaded sample of every frame to the
// texels, once per (volume, TF, light, domain, ...) (server/render/light_volume.py caches it).
// Compiled with the frame's own defines (SHADOWS 1, LIGHT_VOLUME 0), so the extinction, clip, labels
// and gradient opacity are the frame's.
layout(local_size_x = 4, local_size_y = 4, local_size_z = 4) in;

#include "common/march.glsl"

layout(r32f, binding = 1) uniform writeonly image3D u_light_volume_out;  // LIGHT_VOLUME_IMAGE_UNIT
uniform ivec3 u_lv_size;     // texels per axis: (dims - 1) * factor + 1
uniform float u_lv_factor;

void main() {
    ivec3 k = ivec3(gl_GlobalInvocationID);
    if (any(greaterThanEqual(k, u_lv_size))) return;
    vec3 p = vec3(k) / u_lv_factor;  // index space
    imageStore(u_light_volume_out, k, vec4(light_transmittance(p, vec3(0.0)), 0.0, 0.0, 1.0));
}
