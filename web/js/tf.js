// tf.js: the transfer function as the contract defines it, evaluated the one way the page knows. The
// editor's curve, colour bar, point colours and readouts all come from here, so what the editor draws is
// what the service renders.
//
// A TF channel is a list of points [value, y...] in non-decreasing value order: piecewise linear between
// points, constant beyond the end points; at a repeated value the first point is the limit from below, the
// last the limit from above (a step), and AT that value the function takes the LAST point's value. Points
// strictly inside a run of equal values are not part of the function.
//
// Colours are linear RGB in [0, 1]; the service writes them to 8 bits with no transfer curve, so a colour's
// hex (value x 255) is exactly what shows on screen, and hexOf / rgbOf are that mapping.

export const hexOf = (r, g, b) =>
  "#" + [r, g, b].map((c) => Math.round(Math.max(0, Math.min(1, c)) * 255).toString(16).padStart(2, "0")).join("");
export const rgbOf = (hex) => [1, 3, 5].map((n) => parseInt(hex.slice(n, n + 2), 16) / 255);

/** The y values (everything after the point's value) of a point list at value v, by the contract's rules. */
export function evaluate(points, v) {
  // The LAST point at or below v: at a step that is the run's last point, the limit from above.
  let i = -1;
  for (let n = 0; n < points.length && points[n][0] <= v; n++) i = n;
  if (i < 0) return points[0].slice(1);
  if (i === points.length - 1) return points[i].slice(1);
  const [a, b] = [points[i], points[i + 1]]; // a[0] <= v < b[0], so b[0] > a[0]
  const t = (v - a[0]) / (b[0] - a[0]);
  return a.slice(1).map((y, c) => y + t * (b[c + 1] - y));
}

/** [r, g, b] of the TF's colour list at value v. */
export const colourAt = (color, v) => evaluate(color, v);

/** alpha of the TF's opacity list at value v. */
export const opacityAt = (opacity, v) => evaluate(opacity, v)[0];

/** The points that define the function: of each run of equal values only its first and last point. */
export function defining(points) {
  return points.filter((p, n) => {
    const prev = points[n - 1];
    const next = points[n + 1];
    return !(prev && next && prev[0] === p[0] && next[0] === p[0]);
  });
}

/**
 * The function over [lo, hi] as polyline vertices [value, y...]: the ends at lo and hi, and every defining
 * point inside, a step as two vertices at one value (a vertical edge). Drawn with straight segments (a
 * polyline, a canvas or CSS gradient), this IS the function: it is linear between these vertices.
 */
export function vertices(points, lo, hi) {
  const out = defining(points).filter((p) => p[0] >= lo && p[0] <= hi);
  if (!out.length || out[0][0] > lo) out.unshift([lo, ...evaluate(points, lo)]);
  if (out[out.length - 1][0] < hi) out.push([hi, ...evaluate(points, hi)]);
  return out;
}
