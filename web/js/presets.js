// presets.js: transfer-function presets (web/presets/*.json, listed in web/presets/index.json) and the
// step that builds one for the loaded volume's value range; the slice window presets of CT reading.
//
// Preset file: {name, description, units, color, opacity, unit_distance_voxels, mode?, shading?,
// reference_range?}. `units` says what the values of `color` / `opacity` mean:
// * "relative": fractions of the volume's range, 0 = its minimum, 1 = its maximum.
// * "hu": Hounsfield units. Used as they are when the volume looks like CT (its range reaches below
//   -500 and above 500); otherwise mapped linearly from `reference_range` onto the volume's range, so a
//   CT preset still gives something sensible on, say, CT stored as unsigned 8-bit.
// `unit_distance_voxels` is the TF's unit distance in voxels of the smallest spacing, which keeps the
// look of a preset independent of the volume's millimetre size.

export const looksLikeCT = (meta) => meta.range[0] <= -500 && meta.range[1] >= 500;
const HU_REFERENCE = [-1024, 3071];

/** The common CT windows (width, level in HU), as radiology reads them. */
export const WINDOW_PRESETS = [
  { name: "brain", label: "Brain (W 80, L 40)", window: 80, level: 40 },
  { name: "bone", label: "Bone (W 1800, L 400)", window: 1800, level: 400 },
  { name: "lung", label: "Lung (W 1500, L -600)", window: 1500, level: -600 },
  { name: "abdomen", label: "Abdomen (W 400, L 50)", window: 400, level: 50 },
];

/** A window preset for a volume: as it is for CT; mapped from HU_REFERENCE onto the range otherwise
 * (as the HU presets are), so it still picks the same part of, say, CT stored as unsigned 8-bit. */
export function windowFor(preset, meta) {
  if (looksLikeCT(meta)) return { window: preset.window, level: preset.level };
  const [lo, hi0] = meta.range;
  const hi = hi0 > lo ? hi0 : lo + 1;
  const [r0, r1] = HU_REFERENCE;
  const k = (hi - lo) / (r1 - r0);
  return { window: preset.window * k, level: lo + (preset.level - r0) * k };
}

export async function loadPresets() {
  const names = await (await fetch("presets/index.json")).json();
  return Promise.all(names.map(async (n) => ({ file: n, ...(await (await fetch(`presets/${n}`)).json()) })));
}

/** The contract TF (plus the preset's suggested mode and shading) for a volume's metadata. */
export function buildPreset(preset, meta) {
  const [lo, hi0] = meta.range;
  const hi = hi0 > lo ? hi0 : lo + 1;
  let map;
  if (preset.units === "relative") {
    map = (t) => lo + t * (hi - lo);
  } else if (preset.units === "hu") {
    const [r0, r1] = preset.reference_range || HU_REFERENCE;
    map = looksLikeCT(meta) ? (v) => v : (v) => lo + ((v - r0) / (r1 - r0)) * (hi - lo);
  } else {
    throw new Error(`preset ${preset.name}: units must be "relative" or "hu", not ${preset.units}`);
  }
  const spacing = Math.min(...meta.spacing);
  return {
    tf: {
      color: preset.color.map(([v, r, g, b]) => [map(v), r, g, b]),
      opacity: preset.opacity.map(([v, a]) => [map(v), a]),
      unit_distance: (preset.unit_distance_voxels ?? 1) * spacing,
    },
    mode: preset.mode ?? null,
    shading: preset.shading ?? null,
  };
}

/** Read a TF from JSON text: the contract's TF object, a saved scene ({scene: {transfer_function}}) or a
 * Scene body. Throws an Error naming what is wrong. */
export function parseTF(text) {
  const obj = JSON.parse(text);
  const tf = obj.transfer_function || obj.scene?.transfer_function || obj;
  const ok = (list, width) => Array.isArray(list) && list.length > 0 && list.every((p) => Array.isArray(p) && p.length === width && p.every(Number.isFinite));
  if (!ok(tf.color, 4)) throw new Error("color must be a non-empty list of [value, r, g, b]");
  if (!ok(tf.opacity, 2)) throw new Error("opacity must be a non-empty list of [value, alpha]");
  const sorted = (list) => list.every((p, n) => n === 0 || p[0] >= list[n - 1][0]);
  if (!sorted(tf.color) || !sorted(tf.opacity)) throw new Error("points must be in non-decreasing value order");
  return { color: tf.color, opacity: tf.opacity, unit_distance: tf.unit_distance ?? 1 };
}
