// Pixel rays exactly as the contract defines them (server/core/camera.py is the reference):
// x = (2(col + dx)/W - 1) W/H, y = 1 - 2(row + dy)/H, row 0 = TOP. GL's window origin is the bottom-left,
// so row = H - 1 - px.y for the pixel's window coordinates px (common/march.glsl); the host flips the
// read-back image to put row 0 first.

struct Ray {
    vec3 origin;  // INDEX space
    vec3 dir;     // INDEX-space displacement per WORLD unit of length (|world dir| = 1)
};

Ray pixel_ray(vec2 px, vec2 offset) {
    float col = px.x;
    float row = u_resolution.y - 1.0 - px.y;
    float x = (2.0 * (col + offset.x) / u_resolution.x - 1.0) * (u_resolution.x / u_resolution.y);
    float y = 1.0 - 2.0 * (row + offset.y) / u_resolution.y;
    Ray r;
    if (u_orthographic) {
        r.origin = u_eye + u_world_to_index * (u_half_height * (x * u_right + y * u_up));
        r.dir = u_world_to_index * u_forward;
    } else {
        r.origin = u_eye;
        r.dir = u_world_to_index * normalize(u_forward + u_tan_half_fov * (x * u_right + y * u_up));
    }
    return r;
}
