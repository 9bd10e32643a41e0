// gradient-opacity.js: the gradient-opacity curve under the TF editor (Scene v2 `gradient_opacity`,
// composite only): a ramp G(g) from 0 at `from` to 1 at `to` over the gradient magnitude g (data units per
// mm), drawn over the histogram of g (GET /volumes/{id}/histogram?of=gradient, fetched when first
// switched on). Off, the field is left out and the frame is the one without it.

import * as api from "./api.js";

export class GradientOpacity {
  /** hooks: {change()} */
  constructor(root, hooks) {
    this.hooks = hooks;
    this.meta = null;
    this.hist = null;
    root.innerHTML = `<label class="check"><input type="checkbox" data-testid="gradient-opacity-on"> Gradient opacity
        <span class="dim">(composite: flat regions fade)</span></label>
      <canvas width="300" height="40" aria-hidden="true"></canvas>
      <label>from <output></output><input type="range" min="0" max="1" step="any" value="0.05" data-testid="gradient-opacity-from"></label>
      <label>to <output></output><input type="range" min="0" max="1" step="any" value="0.3" data-testid="gradient-opacity-to"></label>`;
    this.on = root.querySelector("[data-testid=gradient-opacity-on]");
    this.canvas = root.querySelector("canvas");
    [this.from, this.to] = root.querySelectorAll("input[type=range]");
    this.outs = root.querySelectorAll("output");
    this.on.addEventListener("change", async () => {
      if (this.on.checked) await this.load();
      this.hooks.change();
    });
    for (const r of [this.from, this.to]) {
      r.addEventListener("input", () => {
        if (Number(this.to.value) <= Number(this.from.value)) (r === this.to ? this.to : this.from).value =
          r === this.to ? String(Number(this.from.value) + 1e-3) : String(Number(this.to.value) - 1e-3);
        this.draw();
        if (this.on.checked) this.hooks.change();
      });
    }
  }

  setVolume(meta) {
    this.meta = meta;
    this.hist = null;
    this.on.checked = false;
    this.draw();
  }

  async load() {
    if (this.hist || !this.meta) return;
    this.hist = await api.histogram(this.meta.id, 128, "gradient");
    const top = this.hist.edges[this.hist.edges.length - 1];
    for (const r of [this.from, this.to]) r.max = String(top);
    this.from.value = String(0.05 * top);
    this.to.value = String(0.3 * top);
    this.draw();
  }

  draw() {
    const g = this.canvas.getContext("2d");
    const { width: w, height: h } = this.canvas;
    g.clearRect(0, 0, w, h);
    this.outs[0].textContent = Number(this.from.value).toPrecision(3);
    this.outs[1].textContent = Number(this.to.value).toPrecision(3);
    if (!this.hist) return;
    const top = this.hist.edges[this.hist.edges.length - 1];
    const peak = Math.log1p(Math.max(...this.hist.counts));
    g.fillStyle = "rgba(160, 170, 190, 0.6)";
    this.hist.counts.forEach((c, i) => {
      const bh = (Math.log1p(c) / peak) * h;
      g.fillRect((i / this.hist.counts.length) * w, h - bh, w / this.hist.counts.length + 0.5, bh);
    });
    g.strokeStyle = "#f0b040";
    g.beginPath();
    const x0 = (Number(this.from.value) / top) * w;
    const x1 = (Number(this.to.value) / top) * w;
    g.moveTo(0, h - 1);
    g.lineTo(x0, h - 1);
    g.lineTo(x1, 1);
    g.lineTo(w, 1);
    g.stroke();
  }

  sceneFields() {
    if (!this.on.checked || !this.hist) return {};
    return { gradient_opacity: [[Number(this.from.value), 0], [Number(this.to.value), 1]] };
  }
}
