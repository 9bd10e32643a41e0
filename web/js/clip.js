// clip.js: the crop box and the clip planes (Scene v2 `crop`, `clip_planes`).
//
// Crop: per-axis range sliders in the volume's INDEX space (i, j, k, continuous, [0, n - 1]), a reset, and
// "crop to the visible region": the index bounding box of the part of the volume the 3D view shows (grid
// points of the box, 17 per axis, projected with the contract's camera; the box of those that land in the
// frame, widened by one grid step so nothing visible is lost).
// Clip planes: "+ axial / coronal / sagittal" adds a plane through the current slice position of that view
// (world z, y or x), which MOVES WITH THAT SLICE. A new plane keeps the half away from the camera: the side
// facing the camera is cut away, so what lies behind the slice comes into view. Each plane can be flipped,
// switched off and removed; at most 6.

const AXES = { sagittal: 0, coronal: 1, axial: 2 }; // world axis along the view's normal
const MAX_PLANES = 6;
const GRID = 17;

export class ClipControls {
  /** hooks: {change(), camera() -> contract camera, frame() -> {width, height}, slicePoint() -> [x, y, z]} */
  constructor(root, hooks) {
    this.hooks = hooks;
    this.meta = null;
    this.crop = null; // {min, max} or null (the whole box)
    this.planes = []; // {axis, sign, on}
    root.innerHTML = `
      <h2>Crop &amp; clip</h2>
      <div class="crop-box" data-testid="crop-box"></div>
      <div class="row"><button data-testid="crop-reset" id="crop-reset" class="ghost">Reset crop</button>
        <button data-testid="crop-visible" id="crop-visible" class="ghost" title="Crop to what the 3D view shows">Crop to view</button></div>
      <div class="row clip-add">add a plane at the slice:
        <button data-testid="clip-add-axial" class="ghost">axial</button>
        <button data-testid="clip-add-coronal" class="ghost">coronal</button>
        <button data-testid="clip-add-sagittal" class="ghost">sagittal</button></div>
      <ul class="clip-list" data-testid="clip-list"></ul>`;
    this.box = root.querySelector("[data-testid=crop-box]");
    this.list = root.querySelector("[data-testid=clip-list]");
    root.querySelector("#crop-reset").addEventListener("click", () => this.setCrop(null));
    root.querySelector("#crop-visible").addEventListener("click", () => this.setCrop(this.visibleBox()));
    for (const [name, axis] of Object.entries(AXES)) {
      root.querySelector(`[data-testid=clip-add-${name}]`).addEventListener("click", () => this.addPlane(axis));
    }
  }

  setVolume(meta) {
    this.meta = meta;
    this.crop = null;
    this.planes = [];
    this.box.replaceChildren(...[0, 1, 2].map((a) => this.axisRow(a)));
    this.showPlanes();
  }

  axisRow(a) {
    const n = this.meta.dims[a] - 1;
    const row = document.createElement("div");
    row.className = "crop-axis";
    row.innerHTML = `<span>${"ijk"[a]}</span>
      <input type="range" min="0" max="${n}" step="any" value="0" data-testid="crop-${"ijk"[a]}-min" aria-label="crop ${"ijk"[a]} from">
      <input type="range" min="0" max="${n}" step="any" value="${n}" data-testid="crop-${"ijk"[a]}-max" aria-label="crop ${"ijk"[a]} to">`;
    const [lo, hi] = row.querySelectorAll("input");
    const read = () => {
      const min = [0, 1, 2].map((b) => Number(this.box.querySelectorAll("input")[2 * b].value));
      const max = [0, 1, 2].map((b) => Number(this.box.querySelectorAll("input")[2 * b + 1].value));
      this.crop = min.every((v, b) => v === 0 && max[b] === this.meta.dims[b] - 1) ? null : { min, max };
      this.hooks.change();
    };
    // keep min < max by at least a hundredth of a sample, as the contract requires
    lo.addEventListener("input", () => { if (Number(lo.value) >= Number(hi.value)) lo.value = String(Number(hi.value) - 0.01); read(); });
    hi.addEventListener("input", () => { if (Number(hi.value) <= Number(lo.value)) hi.value = String(Number(lo.value) + 0.01); read(); });
    return row;
  }

  setCrop(crop) {
    this.crop = crop;
    const inputs = this.box.querySelectorAll("input");
    for (const a of [0, 1, 2]) {
      inputs[2 * a].value = String(crop ? crop.min[a] : 0);
      inputs[2 * a + 1].value = String(crop ? crop.max[a] : this.meta.dims[a] - 1);
    }
    this.hooks.change();
  }

  /** World point of continuous index ijk. */
  world(ijk) {
    const m = this.meta;
    return [0, 1, 2].map((r) => m.origin[r] + [0, 1, 2].reduce((s, c) => s + m.direction[r][c] * m.spacing[c] * ijk[c], 0));
  }

  /** The index box of the grid points the camera sees inside the frame (module comment), or null. */
  visibleBox() {
    const cam = this.hooks.camera();
    const { width, height } = this.hooks.frame();
    const sub = (a, b) => a.map((v, i) => v - b[i]);
    const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    const cross = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
    const norm = (a) => a.map((v) => v / Math.hypot(...a));
    const fwd = norm(sub(cam.target, cam.position));
    const right = norm(cross(fwd, cam.up));
    const up = cross(right, fwd);
    const aspect = width / height;
    const tan = Math.tan((cam.fov_deg * Math.PI) / 360);
    const n = this.meta.dims.map((d) => d - 1);
    const lo = [Infinity, Infinity, Infinity];
    const hi = [-Infinity, -Infinity, -Infinity];
    for (let a = 0; a < GRID; a++) for (let b = 0; b < GRID; b++) for (let c = 0; c < GRID; c++) {
      const ijk = [a, b, c].map((t, ax) => (t / (GRID - 1)) * n[ax]);
      const v = sub(this.world(ijk), cam.position);
      let x;
      let y;
      if (cam.projection === "orthographic") {
        x = dot(v, right) / (cam.ortho_height / 2);
        y = dot(v, up) / (cam.ortho_height / 2);
      } else {
        const depth = dot(v, fwd);
        if (depth <= 0) continue;
        x = dot(v, right) / (depth * tan);
        y = dot(v, up) / (depth * tan);
      }
      if (Math.abs(x) > aspect || Math.abs(y) > 1) continue;
      ijk.forEach((t, ax) => { lo[ax] = Math.min(lo[ax], t); hi[ax] = Math.max(hi[ax], t); });
    }
    if (!(lo[0] <= hi[0])) return null;
    const step = n.map((v) => v / (GRID - 1));
    const min = lo.map((v, ax) => Math.max(0, v - step[ax]));
    const max = hi.map((v, ax) => Math.min(n[ax], Math.max(v + step[ax], min[ax] + 0.01)));
    return min.every((v, ax) => v === 0 && max[ax] === n[ax]) ? null : { min, max };
  }

  addPlane(axis) {
    if (!this.meta || this.planes.length >= MAX_PLANES) return;
    const p = this.hooks.slicePoint();
    const cam = this.hooks.camera().position;
    // keep (x - p) . n >= 0 on the side away from the camera: n points away from it
    const sign = cam[axis] > p[axis] ? -1 : 1;
    this.planes.push({ axis, sign, on: true });
    this.showPlanes();
    this.hooks.change();
  }

  showPlanes() {
    const names = ["sagittal (x)", "coronal (y)", "axial (z)"];
    this.list.replaceChildren(...this.planes.map((pl, i) => {
      const li = document.createElement("li");
      li.dataset.testid = `clip-${i}`;
      li.innerHTML = `<label class="check"><input type="checkbox" ${pl.on ? "checked" : ""}> ${names[pl.axis]}
        keeps ${pl.sign > 0 ? "+" : "−"}${"xyz"[pl.axis]}</label>
        <button class="ghost" data-act="flip" title="Keep the other side">flip</button>
        <button class="ghost" data-act="remove" title="Remove this plane">✕</button>`;
      li.querySelector("input").addEventListener("change", (e) => { pl.on = e.target.checked; this.hooks.change(); });
      li.querySelector("[data-act=flip]").addEventListener("click", () => { pl.sign = -pl.sign; this.showPlanes(); this.hooks.change(); });
      li.querySelector("[data-act=remove]").addEventListener("click", () => { this.planes.splice(i, 1); this.showPlanes(); this.hooks.change(); });
      return li;
    }));
    for (const name of Object.keys(AXES)) {
      document.querySelector(`[data-testid=clip-add-${name}]`).disabled = this.planes.length >= MAX_PLANES;
    }
  }

  /** The planes that are on, as their half-spaces at the current slice position (a string). */
  planesKey() {
    const p = this.hooks.slicePoint();
    return this.planes.filter((pl) => pl.on).map((pl) => `${pl.axis}:${pl.sign}:${p[pl.axis]}`).join(",");
  }

  /** Whether a plane that is on moved with its slice since the last frame asked for the fields: the 3D
   * view must then be drawn again (moving another view's slice moves no plane and draws nothing). */
  planesMoved() {
    return this.planesKey() !== this.drawnKey;
  }

  /** The Scene fields: crop and the planes that are on (through the current slice position). */
  sceneFields() {
    const out = {};
    if (this.crop) out.crop = structuredClone(this.crop);
    this.drawnKey = this.planesKey();
    const on = this.planes.filter((pl) => pl.on);
    if (on.length) {
      const p = this.hooks.slicePoint();
      out.clip_planes = on.map((pl) => ({ point: [...p], normal: [0, 1, 2].map((a) => (a === pl.axis ? pl.sign : 0)) }));
    }
    return out;
  }
}
