// slices.js: the axial, coronal and sagittal views (GET /volumes/{id}/slice), each with an index slider.
//
// Interaction, as in clinical viewers: drag horizontally for window, vertically for level (up = higher
// level); double-click resets both; a click without dragging moves the other two planes to that point;
// the wheel steps through slices. Window/level is shared by the three views; the threshold overlay tints
// samples at or above the threshold red (the service draws it).
//
// Orientation: the slice PNG's row 0 is index 0 of the row axis (axis k: rows j, cols i; axis j: rows k,
// cols i; axis i: rows k, cols j). We draw it flipped vertically, so the highest row index is at the top:
// anterior up in the axial view and superior up in the coronal and sagittal views (for RAS-aligned data;
// the edge letters, taken from the direction matrix, say what is where for any orientation). Each view
// keeps the physical aspect from the spacing. Each view schedules its requests with scheduler.js: one in
// flight, the newest state next.

import * as api from "./api.js";
import { axisDirection, directionLetter, dominantAxis, indexToWorld, scale } from "./geometry.js";
import { LatestScheduler } from "./scheduler.js";

const VIEWS = [
  { name: "axial", axis: "k", rows: 1, cols: 0, colour: "#e0554f" },
  { name: "coronal", axis: "j", rows: 2, cols: 0, colour: "#5fbf6a" },
  { name: "sagittal", axis: "i", rows: 2, cols: 1, colour: "#e8c547" },
];
const AXIS_NUM = { i: 0, j: 1, k: 2 };

export class SliceViews {
  /** root: the element to fill; onPlanes({i, j, k}) after an index changes. */
  constructor(root, { onPlanes, onError }) {
    this.onPlanes = onPlanes;
    this.onError = onError;
    this.volume = null;
    this.index = { i: 0, j: 0, k: 0 };
    this.wl = { window: 1, level: 0 };
    this.threshold = null;
    this.views = VIEWS.map((spec) => this.build(root, spec));
  }

  build(root, spec) {
    const el = document.createElement("section");
    el.className = "slice-view";
    el.dataset.testid = `slice-${spec.name}`;
    el.innerHTML = `
      <header><span class="swatch" style="background:${spec.colour}"></span><span class="slice-title">${spec.name}</span>
        <span class="slice-pos"></span></header>
      <div class="slice-canvas-wrap"><canvas></canvas>
        <span class="ori top"></span><span class="ori bottom"></span><span class="ori left"></span><span class="ori right"></span></div>
      <input type="range" min="0" max="0" value="0" data-testid="slice-${spec.name}-index" aria-label="${spec.name} slice index">`;
    root.append(el);
    const view = { ...spec, el, canvas: el.querySelector("canvas"), slider: el.querySelector("input"),
      pos: el.querySelector(".slice-pos"), bitmap: null, shownKey: null, failedKey: null };
    view.scheduler = new LatestScheduler({
      take: () => this.nextJob(view),
      done: (job, bitmap) => {
        view.bitmap = bitmap;
        view.shownKey = job.key;
        view.shownIndex = job.params.index;
        this.paint(view);
      },
      failed: (job, err) => {
        view.failedKey = job.key;
        this.onError(`slice ${view.name}: ${err.detail || err.message}`);
      },
    });
    view.slider.addEventListener("input", () => this.setIndex(view.axis, Number(view.slider.value)));
    this.bindPointer(view);
    new ResizeObserver(() => this.paint(view)).observe(el.querySelector(".slice-canvas-wrap"));
    return view;
  }

  setVolume(meta) {
    this.volume = meta;
    const [lo, hi] = meta.range;
    this.defaultWL = { window: hi > lo ? hi - lo : 1, level: (lo + hi) / 2 };
    this.wl = { ...this.defaultWL };
    this.index = { i: Math.floor(meta.dims[0] / 2), j: Math.floor(meta.dims[1] / 2), k: Math.floor(meta.dims[2] / 2) };
    for (const v of this.views) {
      v.scheduler.abort();
      v.bitmap = null;
      v.slider.max = String(meta.dims[AXIS_NUM[v.axis]] - 1);
      v.slider.value = String(this.index[v.axis]);
      this.paintLetters(v);
    }
    this.refreshAll();
    this.onPlanes({ ...this.index });
  }

  setIndex(axis, n) {
    if (!this.volume) return;
    const max = this.volume.dims[AXIS_NUM[axis]] - 1;
    n = Math.max(0, Math.min(max, Math.round(n)));
    if (n === this.index[axis]) return;
    this.index[axis] = n;
    const view = this.views.find((v) => v.axis === axis);
    view.slider.value = String(n);
    this.fetch(view);
    for (const v of this.views) if (v !== view) this.paint(v); // their crosshairs moved
    this.onPlanes({ ...this.index });
  }

  setWindowLevel(window, level) {
    this.wl = { window: Math.max(1e-6, window), level };
    this.refreshAll();
  }

  setThreshold(t) {
    this.threshold = t;
    this.refreshAll();
  }

  refreshAll() {
    for (const v of this.views) this.fetch(v);
  }

  fetch(view) {
    view.scheduler.pump();
  }

  /** The slice request that brings `view` up to date, or null when its image is current. */
  nextJob(view) {
    if (!this.volume) return null;
    const id = this.volume.id;
    const params = { axis: view.axis, index: this.index[view.axis], window: +this.wl.window.toPrecision(6),
      level: +this.wl.level.toPrecision(6), threshold: this.threshold };
    const key = JSON.stringify([id, params]);
    if (key === view.shownKey || key === view.failedKey) return null;
    return { key, params, run: async (signal) => createImageBitmap(await api.slice(id, params, signal)) };
  }

  /** Fit rectangle of the slice in the canvas (CSS px), keeping the physical aspect. */
  layout(view) {
    const wrap = view.canvas.parentElement;
    const W = wrap.clientWidth;
    const H = wrap.clientHeight;
    const { dims, spacing } = this.volume;
    const mmW = (dims[view.cols] - 1 || 1) * spacing[view.cols];
    const mmH = (dims[view.rows] - 1 || 1) * spacing[view.rows];
    const s = Math.min(W / mmW, H / mmH);
    const w = mmW * s;
    const h = mmH * s;
    return { W, H, x: (W - w) / 2, y: (H - h) / 2, w, h };
  }

  paint(view) {
    const c = view.canvas;
    const wrap = c.parentElement;
    const dpr = window.devicePixelRatio || 1;
    c.width = Math.round(wrap.clientWidth * dpr);
    c.height = Math.round(wrap.clientHeight * dpr);
    const g = c.getContext("2d");
    g.setTransform(dpr, 0, 0, dpr, 0, 0);
    g.clearRect(0, 0, c.width, c.height);
    if (!this.volume) return;
    const L = this.layout(view);
    if (view.bitmap) {
      g.save();
      // Flip vertically: PNG row 0 (row index 0) goes to the BOTTOM, so anterior / superior is up.
      g.translate(L.x, L.y + L.h);
      g.scale(1, -1);
      g.imageSmoothingEnabled = true;
      g.drawImage(view.bitmap, 0, 0, L.w, L.h);
      g.restore();
    }
    // Crosshair: where the other two planes cut this one.
    const { dims } = this.volume;
    for (const other of this.views) {
      if (other === view) continue;
      const n = this.index[other.axis];
      const a = AXIS_NUM[other.axis];
      g.strokeStyle = other.colour;
      g.globalAlpha = 0.6;
      g.lineWidth = 1;
      g.beginPath();
      if (a === view.cols) {
        const x = L.x + (n / Math.max(1, dims[a] - 1)) * L.w;
        g.moveTo(x, L.y);
        g.lineTo(x, L.y + L.h);
      } else if (a === view.rows) {
        const y = L.y + L.h - (n / Math.max(1, dims[a] - 1)) * L.h;
        g.moveTo(L.x, y);
        g.lineTo(L.x + L.w, y);
      }
      g.stroke();
      g.globalAlpha = 1;
    }
    const n = this.index[view.axis];
    const world = indexToWorld(this.volume, this.centreIndex(view.axis, n));
    const a = dominantAxis(axisDirection(this.volume, AXIS_NUM[view.axis]));
    view.pos.textContent = `${n} / ${dims[AXIS_NUM[view.axis]] - 1} · ${"xyz"[a]} ${world[a].toFixed(1)} mm`;
  }

  /** The index point of the crosshair with `axis` set to n. */
  centreIndex(axis, n) {
    const p = [this.index.i, this.index.j, this.index.k];
    p[AXIS_NUM[axis]] = n;
    return p;
  }

  paintLetters(view) {
    const m = this.volume;
    const up = axisDirection(m, view.rows); // highest row index is drawn at the top
    const right = axisDirection(m, view.cols);
    const set = (cls, v) => (view.el.querySelector(`.ori.${cls}`).textContent = directionLetter(v));
    set("top", up);
    set("bottom", scale(up, -1));
    set("right", right);
    set("left", scale(right, -1));
  }

  bindPointer(view) {
    const c = view.canvas;
    let drag = null;
    c.addEventListener("pointerdown", (e) => {
      if (!this.volume) return;
      c.setPointerCapture(e.pointerId);
      drag = { x: e.clientX, y: e.clientY, wl: { ...this.wl }, moved: false, id: e.pointerId };
      e.preventDefault();
    });
    c.addEventListener("pointermove", (e) => {
      if (!drag || drag.id !== e.pointerId) return;
      const dx = e.clientX - drag.x;
      const dy = e.clientY - drag.y;
      if (!drag.moved && Math.hypot(dx, dy) < 3) return;
      drag.moved = true;
      // One full width of drag spans the whole value range; right widens, up raises the level.
      const span = this.defaultWL.window / Math.max(100, c.clientWidth);
      this.setWindowLevel(drag.wl.window * Math.exp(dx / Math.max(100, c.clientWidth) * 2), drag.wl.level - dy * span);
      this.onWindowLevel?.(this.wl);
    });
    c.addEventListener("pointerup", (e) => {
      if (!drag || drag.id !== e.pointerId) return;
      if (!drag.moved) this.jumpTo(view, e);
      drag = null;
    });
    c.addEventListener("dblclick", () => {
      this.setWindowLevel(this.defaultWL.window, this.defaultWL.level);
      this.onWindowLevel?.(this.wl);
    });
    c.addEventListener("wheel", (e) => {
      if (!this.volume) return;
      e.preventDefault();
      this.setIndex(view.axis, this.index[view.axis] + (e.deltaY > 0 ? -1 : 1));
    }, { passive: false });
  }

  /** Move the other two planes to the clicked point. */
  jumpTo(view, e) {
    const L = this.layout(view);
    const r = view.canvas.getBoundingClientRect();
    const fx = (e.clientX - r.left - L.x) / L.w;
    const fy = 1 - (e.clientY - r.top - L.y) / L.h; // flipped: the top is the highest row index
    if (fx < 0 || fx > 1 || fy < 0 || fy > 1) return;
    const { dims } = this.volume;
    const byNum = ["i", "j", "k"];
    this.setIndex(byNum[view.cols], fx * (dims[view.cols] - 1));
    this.setIndex(byNum[view.rows], fy * (dims[view.rows] - 1));
  }
}
