// slices.js: the axial, coronal and sagittal views, planes of the RAS world (GET /volumes/{id}/reslice),
// whatever the volume's index order or orientation, each with a position slider.
//
// Interaction, as in clinical viewers: drag horizontally for window, vertically for level (up = higher
// level); double-click resets both; a click without dragging moves the other two planes to that point;
// the wheel steps through slices. Window/level is shared by the three views; the threshold overlay tints
// samples at or above the threshold red (the service draws it).
//
// Geometry (the contract's reslice grid): one pixel size `ps` for all three planes; on each world axis a,
// where the volume's world bounding box spans [lo, hi], count[a] = floor((hi - lo) / ps + 1e-6) + 1 pixel
// centres lie at lo + n ps. The crosshair is a grid point n = [nx, ny, nz]; each view's slider is n along its normal.
// Display (radiological): axial - image left = patient right (+x), top = anterior (+y); coronal - left =
// right, top = superior (+z); sagittal - left = anterior, top = superior; neurological mirrors axial and
// coronal left-right. The image's row 0 is its top, so it is drawn as it comes, square pixels.
// Each view schedules its requests with scheduler.js: one in flight, the newest state next.

import * as api from "./api.js";
import { worldBounds } from "./geometry.js";
import { LatestScheduler } from "./scheduler.js";

// normal, column and row world axes (0 x, 1 y, 2 z); in the radiological convention both in-plane
// coordinates fall from left to right and from top to bottom.
const VIEWS = [
  { name: "axial", normal: 2, col: 0, row: 1, colour: "#e0554f" },
  { name: "coronal", normal: 1, col: 0, row: 2, colour: "#5fbf6a" },
  { name: "sagittal", normal: 0, col: 1, row: 2, colour: "#e8c547" },
];
export const CONVENTIONS = ["radiological", "neurological"];
const SIDES = ["RL", "AP", "SI"]; // per world axis: the patient side at + (high coordinate), at -
const MAX_PIXELS_PER_SIDE = 512; // the panels are ~250 px wide: a coarser pixel size for big volumes

/** +1 when the in-plane coordinate of world axis `axis` grows from left to right (top to bottom), -1 when it falls. */
export function axisSign(view, axis, convention) {
  if (axis === view.col && convention === "neurological" && view.name !== "sagittal") return 1;
  return -1;
}

/** The patient side at each edge of a view: {left, right, top, bottom}, letters R L A P S I. */
export function edgeLetters(view, convention) {
  const side = (axis, sign) => (sign < 0 ? [SIDES[axis][0], SIDES[axis][1]] : [SIDES[axis][1], SIDES[axis][0]]);
  const [left, right] = side(view.col, axisSign(view, view.col, convention));
  const [top, bottom] = side(view.row, axisSign(view, view.row, convention));
  return { left, right, top, bottom };
}

export class SliceViews {
  /** root: the element to fill; onPlanes({x, y, z}) (world mm) after the crosshair moves; onError(text). */
  constructor(root, { onPlanes, onError }) {
    this.onPlanes = onPlanes;
    this.onError = onError;
    this.volume = null;
    this.n = [0, 0, 0]; // the crosshair's grid point
    this.wl = { window: 1, level: 0 };
    this.threshold = null;
    this.convention = "radiological";
    this.frame = 0;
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
      <input type="range" min="0" max="0" value="0" data-testid="slice-${spec.name}-index" aria-label="${spec.name} slice position">`;
    root.append(el);
    const view = { ...spec, el, canvas: el.querySelector("canvas"), slider: el.querySelector("input"),
      pos: el.querySelector(".slice-pos"), bitmap: null, shownKey: null, failedKey: null };
    view.scheduler = new LatestScheduler({
      take: () => this.nextJob(view),
      done: (job, bitmap) => {
        view.bitmap = bitmap;
        view.shownKey = job.key;
        this.paint(view);
      },
      failed: (job, err) => {
        view.failedKey = job.key;
        this.onError(`slice ${view.name}: ${err.detail || err.message}`);
      },
    });
    view.slider.addEventListener("input", () => this.setPosition(view.normal, Number(view.slider.value)));
    this.bindPointer(view);
    new ResizeObserver(() => this.paint(view)).observe(el.querySelector(".slice-canvas-wrap"));
    return view;
  }

  setVolume(meta) {
    this.volume = meta;
    const [lo, hi] = meta.range;
    this.defaultWL = { window: hi > lo ? hi - lo : 1, level: (lo + hi) / 2 };
    this.wl = { ...this.defaultWL };
    this.frame = 0;
    const { lo: blo, hi: bhi } = worldBounds(meta);
    const extent = [0, 1, 2].map((a) => bhi[a] - blo[a]);
    const ps = Math.max(Math.min(...meta.spacing), Math.max(...extent) / MAX_PIXELS_PER_SIDE);
    this.grid = { lo: blo, hi: bhi, ps, count: extent.map((e) => Math.floor(e / ps + 1e-6) + 1) };
    // The contract's default position: the centre of the bounding box, on the grid.
    this.n = this.grid.count.map((c) => Math.round((c - 1) / 2));
    for (const v of this.views) {
      v.scheduler.abort();
      v.bitmap = null;
      v.shownKey = v.failedKey = null;
      v.slider.max = String(this.grid.count[v.normal] - 1);
      v.slider.value = String(this.n[v.normal]);
      this.paintLetters(v);
    }
    this.refreshAll();
    this.onPlanes(this.world());
  }

  /** The world coordinate (mm) of grid point n on axis a, kept a hair inside the box: the service computes
   * the box's ends in its own order of float operations, and a position an ulp outside would be a 422. */
  coord(a, n) {
    const { lo, hi, ps } = this.grid;
    const eps = 1e-9 * Math.max(1, hi[a] - lo[a]);
    return Math.max(lo[a] + eps, Math.min(hi[a] - eps, lo[a] + n * ps));
  }

  /** The crosshair as a world point {x, y, z}. */
  world() {
    const [x, y, z] = [0, 1, 2].map((a) => this.coord(a, this.n[a]));
    return { x, y, z };
  }

  /** Move the crosshair along world axis a to grid position n. */
  setPosition(a, n) {
    if (!this.volume) return;
    n = Math.max(0, Math.min(this.grid.count[a] - 1, Math.round(n)));
    if (n === this.n[a]) return;
    this.n[a] = n;
    const view = this.views.find((v) => v.normal === a);
    view.slider.value = String(n);
    this.fetch(view);
    for (const v of this.views) if (v !== view) this.paint(v); // their crosshairs moved
    this.onPlanes(this.world());
  }

  /** Put the crosshair on the grid point nearest the world point p ([x, y, z], mm). */
  setWorld(p) {
    if (!this.volume) return;
    for (const a of [0, 1, 2]) this.setPosition(a, (p[a] - this.grid.lo[a]) / this.grid.ps);
  }

  setWindowLevel(window, level) {
    this.wl = { window: Math.max(1e-6, window), level };
    this.refreshAll();
  }

  setThreshold(t) {
    this.threshold = t;
    this.refreshAll();
  }

  setConvention(convention) {
    if (!CONVENTIONS.includes(convention)) return;
    this.convention = convention;
    for (const v of this.views) {
      if (this.volume) this.paintLetters(v);
      this.paint(v); // the crosshair mirrors with the image
    }
    this.refreshAll();
  }

  setFrame(frame) {
    this.frame = frame;
    this.refreshAll();
  }

  refreshAll() {
    for (const v of this.views) this.fetch(v);
  }

  fetch(view) {
    view.scheduler.pump();
  }

  /** The reslice request that brings `view` up to date, or null when its image is current. */
  nextJob(view) {
    if (!this.volume) return null;
    const id = this.volume.id;
    const params = {
      plane: view.name,
      position: this.coord(view.normal, this.n[view.normal]),
      pixel_size: this.grid.ps,
      convention: this.convention,
      window: +this.wl.window.toPrecision(6),
      level: +this.wl.level.toPrecision(6),
      threshold: this.threshold,
      frame: this.volume.frames > 1 ? this.frame : null,
    };
    const key = JSON.stringify([id, params]);
    if (key === view.shownKey || key === view.failedKey) return null;
    return { key, params, run: async (signal) => createImageBitmap(await api.reslice(id, params, signal)) };
  }

  /** The image size (pixels) of a view: the grid's counts along its in-plane axes. */
  imageSize(view) {
    return { W: this.grid.count[view.col], H: this.grid.count[view.row] };
  }

  /** Fit rectangle of the slice in the canvas (CSS px), square pixels. */
  layout(view) {
    const wrap = view.canvas.parentElement;
    const cw = wrap.clientWidth;
    const ch = wrap.clientHeight;
    const { W, H } = this.imageSize(view);
    const s = Math.min(cw / W, ch / H);
    const w = W * s;
    const h = H * s;
    return { x: (cw - w) / 2, y: (ch - h) / 2, w, h, W, H };
  }

  /** Image column (row) of grid position n along in-plane axis a: count - 1 - n where the coordinate falls. */
  pixelOf(view, a, n) {
    return axisSign(view, a, this.convention) < 0 ? this.grid.count[a] - 1 - n : n;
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
      g.imageSmoothingEnabled = true;
      g.drawImage(view.bitmap, L.x, L.y, L.w, L.h);
    }
    // Crosshair: where the other two planes cut this one, through pixel centres.
    for (const other of this.views) {
      if (other === view) continue;
      const a = other.normal;
      g.strokeStyle = other.colour;
      g.globalAlpha = 0.6;
      g.lineWidth = 1;
      g.beginPath();
      if (a === view.col) {
        const x = L.x + ((this.pixelOf(view, a, this.n[a]) + 0.5) / L.W) * L.w;
        g.moveTo(x, L.y);
        g.lineTo(x, L.y + L.h);
      } else {
        const y = L.y + ((this.pixelOf(view, a, this.n[a]) + 0.5) / L.H) * L.h;
        g.moveTo(L.x, y);
        g.lineTo(L.x + L.w, y);
      }
      g.stroke();
      g.globalAlpha = 1;
    }
    const a = view.normal;
    view.pos.textContent = `${this.n[a]} / ${this.grid.count[a] - 1} · ${"xyz"[a]} ${this.coord(a, this.n[a]).toFixed(1)} mm`;
  }

  paintLetters(view) {
    const letters = edgeLetters(view, this.convention);
    for (const [cls, letter] of Object.entries(letters)) view.el.querySelector(`.ori.${cls}`).textContent = letter;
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
      this.setPosition(view.normal, this.n[view.normal] + (e.deltaY > 0 ? -1 : 1));
    }, { passive: false });
  }

  /** Move the other two planes to the clicked point. */
  jumpTo(view, e) {
    const L = this.layout(view);
    const r = view.canvas.getBoundingClientRect();
    const col = Math.floor(((e.clientX - r.left - L.x) / L.w) * L.W);
    const row = Math.floor(((e.clientY - r.top - L.y) / L.h) * L.H);
    if (col < 0 || col >= L.W || row < 0 || row >= L.H) return;
    // pixelOf is its own inverse: the grid position of a pixel is pixelOf of that pixel
    this.setPosition(view.col, this.pixelOf(view, view.col, col));
    this.setPosition(view.row, this.pixelOf(view, view.row, row));
  }
}
