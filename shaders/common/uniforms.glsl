// Every uniform of the raycaster. Spaces: "index" = continuous voxel indices (i, j, k), the domain is the
// closed box [0, n-1]; "world" = the contract's world frame. Ray parameters t are WORLD lengths.
uniform sampler3D u_volume;      // the volume at its native precision, GL_LINEAR, clamp to edge
uniform vec3 u_dims;             // (nx, ny, nz)
uniform vec3 u_inv_dims;         // 1 / u_dims: a product per sample instead of a division
uniform vec2 u_value_affine;     // data value = texel * x + y (undoes normalisation, and int bias)
uniform vec2 u_value_bounds;     // MIP / MinIP stop there: the data range, cut where the TF turns flat
uniform float u_value_norm;      // 1 / max|v| (1 for all-zero data): keeps sums of values finite
uniform int u_zero;              // 0: ROLLED(n) (common/defines.glsl) adds it to a loop count

uniform sampler2D u_tf;          // (N x 1) RGBA32F lookup table of the transfer function
uniform vec3 u_tf_affine;        // texture coordinate = (value * x) * y + z (a split so that the scale
                                 // stays a normal float32 for data near the float32 limits)
uniform float u_unit_distance;   // the TF's unit_distance (world)

uniform vec2 u_resolution;       // (width, height) of the image
uniform bool u_orthographic;
uniform vec3 u_eye;              // camera position, INDEX space
uniform vec3 u_forward;          // camera frame, WORLD space, unit vectors
uniform vec3 u_right;
uniform vec3 u_up;
uniform float u_tan_half_fov;    // perspective
uniform float u_half_height;     // orthographic: ortho_height / 2
uniform mat3 u_world_to_index;   // linear part of the inverse of index_to_world_matrix()

uniform float u_step;            // sample_distance (world)
uniform int u_max_steps;         // safety bound on segments per ray (the host refuses longer rays)
uniform int u_spp;               // rays per pixel
uniform vec2 u_offsets[64];      // their offsets from the pixel's top-left corner, in pixels
uniform vec3 u_background;
uniform float u_termination;     // composite stops once T < this (1e-4; 0: never, for the error estimate)

uniform mat3 u_gradient_to_world; // index-space gradient -> world gradient: D diag(1 / spacing)
uniform float u_gradient_scale;   // texel differences -> data differences * u_value_norm
uniform float u_gradient_epsilon; // |grad v| (world, times u_value_norm) at or below this vanishes
uniform vec3 u_light;             // headlight, WORLD: L = V = H = -forward
uniform float u_ambient;
uniform float u_diffuse;
uniform float u_specular;
uniform float u_shininess;

uniform float u_iso_value;
uniform vec3 u_iso_color;         // c(iso_value), evaluated exactly on the host
