// controls.js: the render controls (mode, iso value, volume model, shading, interpolation, quality,
// background, projection, error estimate) read into the Scene fields of the contract. Only the fields a
// control sets are produced; the viewer adds camera, size and format (and leaves `estimate_error` out of
// interactive frames: the estimate costs a second, finer frame).
//
// Scene fields of a loaded view that no control shows as they are (free clip planes, light, gradient
// opacity, labels; main.js hands `crop` to the crop box) are carried through (`apply`), so a scene made
// by a script renders, reloads and saves whole; they are shown as a note with a button to drop them, and
// dropped when another volume opens. A control that sets the same field (clip.js, segments.js,
// gradient-opacity.js) overrides the carried value.

import { hexOf, rgbOf } from "./tf.js";

const $ = (id) => document.getElementById(id);
export const CARRIED_FIELDS = ["clip_planes", "light", "gradient_opacity", "labels"];

export class Controls {
  /** hooks: {change(), projection(projection, fovDeg)} */
  constructor(hooks) {
    this.hooks = hooks;
    this.range = [0, 1];
    this.minSpacing = 1;
    this.carried = {}; // CARRIED_FIELDS of a loaded scene
    $("carried-clear").addEventListener("click", () => {
      this.carried = {};
      this.showCarried();
      this.hooks.change();
    });
    const ids = ["mode", "volume-model", "shading", "interpolation", "quality", "background",
      "sh-ambient", "sh-diffuse", "sh-specular", "sh-shininess", "estimate-error"];
    for (const id of ids) $(id).addEventListener("input", () => this.changed());
    $("iso").addEventListener("input", () => this.changed());
    $("projection").addEventListener("input", () => this.projectionChanged());
    $("fov").addEventListener("input", () => this.projectionChanged());
    this.showOutputs();
  }

  setVolume(meta) {
    const [lo, hi] = meta.range;
    this.range = [lo, hi > lo ? hi : lo + 1];
    this.minSpacing = Math.min(...meta.spacing);
    const iso = $("iso");
    iso.min = String(this.range[0]);
    iso.max = String(this.range[1]);
    iso.step = meta.dtype.includes("int") ? "1" : String((this.range[1] - this.range[0]) / 1000);
    iso.value = String(this.range[0] + 0.35 * (this.range[1] - this.range[0]));
    this.carried = {};
    this.showCarried();
    this.showOutputs();
  }

  showCarried() {
    const names = Object.keys(this.carried);
    $("carried").hidden = !names.length;
    $("carried-names").textContent = names.join(", ");
  }

  setMode(mode) {
    $("mode").value = mode;
    this.showOutputs();
  }

  setShading(on) {
    $("shading").checked = on;
    this.showOutputs();
  }

  changed() {
    this.showOutputs();
    this.hooks.change();
  }

  projectionChanged() {
    this.showOutputs();
    this.hooks.projection($("projection").value, Number($("fov").value));
  }

  /** Show the values beside the sliders and only the rows that apply to the mode. */
  showOutputs() {
    const mode = $("mode").value;
    document.querySelector(".iso-row").hidden = mode !== "isosurface";
    document.querySelector(".composite-row").hidden = mode !== "composite";
    const shadable = mode === "composite" || mode === "isosurface";
    $("shading").closest("label").hidden = !shadable;
    $("shading-params").hidden = !shadable || !$("shading").checked;
    $("iso-out").textContent = (+Number($("iso").value).toPrecision(5)).toString();
    $("fov-out").textContent = `${$("fov").value}°`;
    document.querySelector(".fov-row").hidden = $("projection").value !== "perspective";
    for (const input of $("shading-params").querySelectorAll("input")) {
      input.previousElementSibling.textContent = input.value;
    }
  }

  /** Set the controls from Scene fields (a saved scene); fields left out keep their control. */
  apply(f) {
    const set = (id, v) => v !== undefined && v !== null && ($(id).value = String(v));
    set("mode", f.mode);
    set("volume-model", f.volume_model);
    set("interpolation", f.interpolation);
    if ("sample_distance" in f) {
      const q = f.sample_distance == null ? "auto" : String(+(f.sample_distance / this.minSpacing).toPrecision(6));
      $("quality").value = [...$("quality").options].some((o) => o.value === q) ? q : "auto";
    }
    if ("shading" in f) {
      $("shading").checked = !!f.shading;
      if (f.shading) {
        for (const k of ["ambient", "diffuse", "specular", "shininess"]) set(`sh-${k}`, f.shading[k]);
      }
    }
    if (Array.isArray(f.background)) $("background").value = hexOf(...f.background);
    set("iso", f.iso_value);
    if ("estimate_error" in f) $("estimate-error").checked = f.estimate_error === true;
    if (f.projection) $("projection").value = f.projection;
    if (f.fov_deg) $("fov").value = String(Math.round(f.fov_deg));
    this.carried = {};
    for (const k of CARRIED_FIELDS) {
      const v = f[k];
      if (v !== null && v !== undefined && !(Array.isArray(v) && !v.length)) this.carried[k] = structuredClone(v);
    }
    this.showCarried();
    this.showOutputs();
  }

  /** The Scene fields these controls define (contract names and defaults). */
  sceneFields() {
    const mode = $("mode").value;
    const q = $("quality").value;
    const fields = {
      mode,
      volume_model: $("volume-model").value,
      interpolation: $("interpolation").value,
      sample_distance: q === "auto" ? null : Number(q) * this.minSpacing,
      shading: null,
      background: rgbOf($("background").value),
    };
    if ($("shading").checked && (mode === "composite" || mode === "isosurface")) {
      fields.shading = {
        ambient: Number($("sh-ambient").value),
        diffuse: Number($("sh-diffuse").value),
        specular: Number($("sh-specular").value),
        shininess: Number($("sh-shininess").value),
      };
    }
    if (mode === "isosurface") fields.iso_value = Number($("iso").value);
    // only when asked: a v1 service knows no such field, and false is the contract's default
    if ($("estimate-error").checked) fields.estimate_error = true;
    return { ...fields, ...structuredClone(this.carried) };
  }
}
