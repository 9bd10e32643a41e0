// geometry.js: small vector math and the contract's geometry, shared by the viewer and the slice views.
//
// Conventions (the HTTP contract, docs/api.md): world frame RAS (+x right, +y anterior, +z superior), millimetres.
// Sample (i, j, k) lies at origin + D @ (spacing * [i, j, k]); `direction` arrives as 3 ROWS, so
// direction[r][c] is component r of index axis c. Camera: forward = normalize(target - position),
// right = normalize(forward x up), true_up = right x forward; screen x spans [-W/H, W/H], y spans [-1, 1].

export const add = (a, b) => [a[0] + b[0], a[1] + b[1], a[2] + b[2]];
export const sub = (a, b) => [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
export const scale = (a, s) => [a[0] * s, a[1] * s, a[2] * s];
export const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
export const cross = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
export const norm = (a) => Math.hypot(a[0], a[1], a[2]);
export const normalize = (a) => scale(a, 1 / norm(a));
export const deg = (r) => (r * 180) / Math.PI;
export const rad = (d) => (d * Math.PI) / 180;

/** World position of continuous index (i, j, k) of a volume's metadata. */
export function indexToWorld(meta, ijk) {
  const { origin, spacing, direction } = meta;
  const s = [spacing[0] * ijk[0], spacing[1] * ijk[1], spacing[2] * ijk[2]];
  return [0, 1, 2].map((r) => origin[r] + direction[r][0] * s[0] + direction[r][1] * s[1] + direction[r][2] * s[2]);
}

/** The 8 world corners of the rendered domain (the index box [0, n-1] per axis). */
export function worldCorners(meta) {
  const [nx, ny, nz] = meta.dims;
  const out = [];
  for (const k of [0, nz - 1]) for (const j of [0, ny - 1]) for (const i of [0, nx - 1]) out.push(indexToWorld(meta, [i, j, k]));
  return out;
}

/** Centre and bounding-sphere radius of the world bounding box. */
export function worldBounds(meta) {
  const corners = worldCorners(meta);
  const lo = [0, 1, 2].map((a) => Math.min(...corners.map((c) => c[a])));
  const hi = [0, 1, 2].map((a) => Math.max(...corners.map((c) => c[a])));
  const centre = scale(add(lo, hi), 0.5);
  const radius = Math.max(...corners.map((c) => norm(sub(c, centre)))) || 1;
  return { lo, hi, centre, radius };
}

/** Orthonormal camera frame of a contract camera. */
export function cameraBasis(cam) {
  const forward = normalize(sub(cam.target, cam.position));
  const right = normalize(cross(forward, cam.up));
  return { forward, right, up: cross(right, forward) };
}

/**
 * Where world point p lands in a width x height frame rendered with `cam`: {u, v} in pixels from the
 * frame's top-left corner (the contract's pixel formulas inverted), or null behind a perspective eye.
 */
export function projectToFrame(cam, p, width, height) {
  const b = cameraBasis(cam);
  const d = sub(p, cam.position);
  const depth = dot(d, b.forward);
  let x, y;
  if (cam.projection === "orthographic") {
    const h = cam.ortho_height / 2;
    x = dot(d, b.right) / h;
    y = dot(d, b.up) / h;
  } else {
    if (depth <= 1e-9) return null;
    const t = Math.tan(rad(cam.fov_deg) / 2);
    x = dot(d, b.right) / (depth * t);
    y = dot(d, b.up) / (depth * t);
  }
  return { u: ((x * height) / width + 1) * 0.5 * width, v: (1 - y) * 0.5 * height, depth };
}

/** Which world axis (0 x, 1 y, 2 z) a direction mostly runs along. */
export function dominantAxis(v) {
  return [0, 1, 2].reduce((best, i) => (Math.abs(v[i]) > Math.abs(v[best]) ? i : best), 0);
}

/** The patient-direction letter of a world direction's dominant component ("R", "L", "A", "P", "S", "I"). */
export function directionLetter(v) {
  const a = dominantAxis(v);
  return ["LR", "PA", "IS"][a][v[a] >= 0 ? 1 : 0];
}

/** Index axis c ("i" 0, "j" 1, "k" 2) as a world unit vector: column c of the direction matrix. */
export function axisDirection(meta, c) {
  return [meta.direction[0][c], meta.direction[1][c], meta.direction[2][c]];
}
