// tf-editor.js: the transfer-function editor. The volume's histogram (linear or log) sits behind an
// opacity curve (SVG points: click empty space to add, drag to move, double-click or Delete to remove),
// and a colour bar below carries colour stops (click to add, drag to move, click a stop to pick its colour,
// double-click or Delete to remove). The selected point can also be typed: its value and opacity (or colour).
//
// The TF is the contract's: {color: [[value, r, g, b]], opacity: [[value, alpha]], unit_distance}, values in
// the volume's data units, lists kept in non-decreasing value order (the editor never lets a point pass
// its neighbour). Colours are linear RGB in [0, 1]; the service writes them to 8 bits with no transfer curve,
// so a picker's hex/255 is exactly what appears on screen. Everything drawn is evaluated by tf.js, the
// page's one TF evaluation (the contract's, steps included), so the editor shows what the service renders.

import { colourAt, hexOf, rgbOf, vertices } from "./tf.js";

const SVG = "http://www.w3.org/2000/svg";
const PAD = 6; // px kept free around the curve so end points stay grabbable
const DOUBLE_MS = 400;

export class TFEditor {
  /**
   * els: {root (data-testid=tf-editor), canvas, svg, bar, stops, picker (input type=color), readout,
   *   edit: {box, value, opacity, colour} (the typed-entry fields of the selected point, optional)}
   * hooks: {begin(), change(), end()}: a drag started / the TF changed / the drag ended.
   */
  constructor(els, hooks) {
    this.els = els;
    this.hooks = hooks;
    this.range = [0, 1];
    this.hist = null;
    this.log = true;
    this.tf = { color: [[0, 1, 1, 1]], opacity: [[0, 0], [1, 1]], unit_distance: 1 };
    this.selected = null; // {kind: "opacity" | "color", index}
    this.drag = null;
    this.bindCurve();
    this.bindBar();
    this.bindEntry();
    new ResizeObserver(() => this.draw()).observe(els.root);
  }

  setVolume(range, hist) {
    this.range = range[1] > range[0] ? [...range] : [range[0], range[0] + 1];
    this.hist = hist;
    this.draw();
  }

  setTF(tf) {
    this.tf = structuredClone(tf);
    this.selected = null;
    this.draw();
  }

  getTF() {
    return structuredClone(this.tf);
  }

  setLog(on) {
    this.log = on;
    this.draw();
  }

  // ---- coordinates: value <-> x, alpha <-> y, in CSS pixels of the curve area
  size() {
    const r = this.els.svg.getBoundingClientRect();
    return { w: Math.max(1, r.width), h: Math.max(1, r.height), left: r.left, top: r.top };
  }
  xOf(v, w) {
    const [lo, hi] = this.range;
    return PAD + ((v - lo) / (hi - lo)) * (w - 2 * PAD);
  }
  vOf(x, w) {
    const [lo, hi] = this.range;
    return lo + ((x - PAD) / (w - 2 * PAD)) * (hi - lo);
  }
  yOf(a, h) {
    return PAD + (1 - a) * (h - 2 * PAD);
  }
  aOf(y, h) {
    return 1 - (y - PAD) / (h - 2 * PAD);
  }

  /** Clamp value v of point n of `list` between its neighbours (and the range), keeping the order. */
  clampValue(list, n, v) {
    const lo = n > 0 ? list[n - 1][0] : Math.min(this.range[0], list[n][0]);
    const hi = n < list.length - 1 ? list[n + 1][0] : Math.max(this.range[1], list[n][0]);
    return Math.max(lo, Math.min(hi, v));
  }

  bindCurve() {
    const { svg, root } = this.els;
    svg.addEventListener("pointerdown", (e) => {
      if (e.button !== 0) return;
      const { w, h, left, top } = this.size();
      const x = e.clientX - left;
      const y = e.clientY - top;
      let n = Number(e.target.dataset?.index);
      const onPoint = e.target.classList.contains("tf-point") && Number.isInteger(n);
      if (onPoint && this.isDoubleClick("opacity", n)) {
        this.remove({ kind: "opacity", index: n });
        return;
      }
      if (!onPoint) {
        // Click on empty space: a new point there, grabbed at once so click-and-drag places it.
        const v = Math.max(this.range[0], Math.min(this.range[1], this.vOf(x, w)));
        const a = Math.max(0, Math.min(1, this.aOf(y, h)));
        n = this.tf.opacity.findIndex((p) => p[0] > v);
        if (n < 0) n = this.tf.opacity.length;
        this.tf.opacity.splice(n, 0, [v, a]);
        this.hooks.change();
      }
      this.selected = { kind: "opacity", index: n };
      this.drag = { kind: "opacity", index: n, id: e.pointerId };
      svg.setPointerCapture(e.pointerId);
      root.focus({ preventScroll: true });
      this.hooks.begin();
      this.draw();
      e.preventDefault();
    });
    svg.addEventListener("pointermove", (e) => {
      if (this.drag?.kind !== "opacity" || this.drag.id !== e.pointerId) return;
      const { w, h, left, top } = this.size();
      const list = this.tf.opacity;
      const n = this.drag.index;
      list[n] = [this.clampValue(list, n, this.vOf(e.clientX - left, w)), Math.max(0, Math.min(1, this.aOf(e.clientY - top, h)))];
      this.draw();
      this.hooks.change();
    });
    const end = (e) => {
      if (this.drag?.id !== e.pointerId) return;
      this.drag = null;
      this.hooks.end();
    };
    svg.addEventListener("pointerup", end);
    svg.addEventListener("pointercancel", end);
    root.addEventListener("keydown", (e) => {
      if ((e.key === "Delete" || e.key === "Backspace") && this.selected) {
        this.remove(this.selected);
        e.preventDefault();
      }
    });
  }

  bindBar() {
    const { bar, picker } = this.els;
    const valueAt = (clientX) => {
      const r = bar.getBoundingClientRect();
      return Math.max(this.range[0], Math.min(this.range[1], this.vOf(clientX - r.left, r.width)));
    };
    bar.addEventListener("pointerdown", (e) => {
      if (e.button !== 0) return;
      let n = Number(e.target.dataset?.index);
      const onStop = e.target.classList.contains("tf-stop") && Number.isInteger(n);
      if (onStop && this.isDoubleClick("color", n)) {
        clearTimeout(this.pickTimer);
        this.remove({ kind: "color", index: n });
        return;
      }
      if (!onStop) {
        const v = valueAt(e.clientX);
        n = this.tf.color.findIndex((p) => p[0] > v);
        if (n < 0) n = this.tf.color.length;
        this.tf.color.splice(n, 0, [v, ...colourAt(this.tf.color, v)]);
        this.hooks.change();
      }
      this.selected = { kind: "color", index: n };
      this.drag = { kind: "color", index: n, id: e.pointerId, x0: e.clientX, moved: !onStop };
      bar.setPointerCapture(e.pointerId);
      this.els.root.focus({ preventScroll: true });
      this.hooks.begin();
      this.draw();
      e.preventDefault();
    });
    bar.addEventListener("pointermove", (e) => {
      if (this.drag?.kind !== "color" || this.drag.id !== e.pointerId) return;
      if (Math.abs(e.clientX - this.drag.x0) < 3 && !this.drag.moved) return;
      this.drag.moved = true;
      const list = this.tf.color;
      const n = this.drag.index;
      list[n][0] = this.clampValue(list, n, valueAt(e.clientX));
      this.draw();
      this.hooks.change();
    });
    bar.addEventListener("pointerup", (e) => {
      if (this.drag?.id !== e.pointerId) return;
      const { index, moved } = this.drag;
      this.drag = null;
      this.hooks.end();
      // A click (no drag) on a stop opens the colour picker, once it is clear it was not a double click.
      clearTimeout(this.pickTimer);
      if (!moved) this.pickTimer = setTimeout(() => this.pickColour(index), DOUBLE_MS);
    });
    picker.addEventListener("input", () => {
      const n = this.pickerIndex;
      if (n == null || !this.tf.color[n]) return;
      this.tf.color[n] = [this.tf.color[n][0], ...rgbOf(picker.value)];
      this.draw();
      this.hooks.change();
    });
  }

  /** Typed entry: the selected point's value (kept between its neighbours) and opacity or colour. */
  bindEntry() {
    const e = this.els.edit;
    if (!e) return;
    const point = () => this.selected && (this.selected.kind === "opacity" ? this.tf.opacity : this.tf.color)[this.selected.index];
    const commit = () => {
      this.draw();
      this.hooks.change();
      this.hooks.end();
    };
    e.value.addEventListener("change", () => {
      const p = point();
      const v = Number(e.value.value);
      if (!p || e.value.value === "" || !Number.isFinite(v)) return this.showSelected();
      // typed: anywhere between the neighbours (an end point may leave the data range)
      const list = this.selected.kind === "opacity" ? this.tf.opacity : this.tf.color;
      const n = this.selected.index;
      p[0] = Math.max(n > 0 ? list[n - 1][0] : -Infinity, Math.min(n < list.length - 1 ? list[n + 1][0] : Infinity, v));
      commit();
    });
    e.opacity.addEventListener("change", () => {
      const p = point();
      const a = Number(e.opacity.value);
      if (!p || this.selected.kind !== "opacity" || e.opacity.value === "" || !Number.isFinite(a)) return this.showSelected();
      p[1] = Math.max(0, Math.min(1, a));
      commit();
    });
    e.colour.addEventListener("input", () => {
      const p = point();
      if (!p || this.selected.kind !== "color") return;
      p.splice(1, 3, ...rgbOf(e.colour.value));
      commit();
    });
  }

  /** Select a point for typed entry: kind "opacity" or "color", its index. */
  select(kind, index) {
    const list = kind === "opacity" ? this.tf.opacity : this.tf.color;
    this.selected = list[index] ? { kind, index } : null;
    this.draw();
  }

  /** A second press on the same point within DOUBLE_MS. Detected by hand rather than with `dblclick`,
   * because every draw replaces the SVG nodes (the browser then sees two different targets), and so
   * that a double tap works on touch screens too. */
  isDoubleClick(kind, index) {
    const now = performance.now();
    const last = this.lastPress;
    this.lastPress = { kind, index, t: now };
    if (last && last.kind === kind && last.index === index && now - last.t < DOUBLE_MS) {
      this.lastPress = null;
      return true;
    }
    return false;
  }

  pickColour(n) {
    const c = this.tf.color[n];
    if (!c) return;
    this.pickerIndex = n;
    this.els.picker.value = hexOf(c[1], c[2], c[3]);
    this.els.picker.click();
  }

  remove({ kind, index }) {
    const list = kind === "opacity" ? this.tf.opacity : this.tf.color;
    if (list.length <= 1) return; // the contract needs at least one point per list
    list.splice(index, 1);
    this.selected = null;
    this.draw();
    this.hooks.change();
    this.hooks.end();
  }

  draw() {
    this.drawHistogram();
    this.drawCurve();
    this.drawBar();
    this.showSelected();
  }

  showSelected() {
    const sel = this.selected;
    const p = sel && (sel.kind === "opacity" ? this.tf.opacity : this.tf.color)[sel.index];
    const v = p ? +p[0].toPrecision(5) : null;
    this.els.readout.textContent = !p ? ""
      : sel.kind === "opacity" ? `value ${v} · opacity ${p[1].toFixed(3)}` : `value ${v} · colour ${hexOf(p[1], p[2], p[3])}`;
    const e = this.els.edit;
    if (!e) return;
    // hidden but still taking its room: the layout must not move under a double click
    e.box.classList.toggle("empty", !p);
    if (!p) return;
    e.box.classList.toggle("opacity", sel.kind === "opacity");
    e.box.classList.toggle("colour", sel.kind === "color");
    // never overwrite the field being typed in
    if (document.activeElement !== e.value) e.value.value = String(v);
    if (sel.kind === "opacity" && document.activeElement !== e.opacity) e.opacity.value = String(+p[1].toFixed(4));
    if (sel.kind === "color") e.colour.value = hexOf(p[1], p[2], p[3]);
  }

  drawHistogram() {
    const c = this.els.canvas;
    const { w, h } = this.size();
    const dpr = window.devicePixelRatio || 1;
    c.width = Math.round(w * dpr);
    c.height = Math.round(h * dpr);
    const g = c.getContext("2d");
    g.setTransform(dpr, 0, 0, dpr, 0, 0);
    g.clearRect(0, 0, w, h);
    // Area under the opacity curve, filled with the TF colours: the TF at a glance.
    const [lo, hi] = this.range;
    const grad = g.createLinearGradient(this.xOf(lo, w), 0, this.xOf(hi, w), 0);
    for (const [v, r, gr, b] of vertices(this.tf.color, lo, hi)) grad.addColorStop((v - lo) / (hi - lo), hexOf(r, gr, b));
    if (this.hist) {
      const { counts } = this.hist;
      // Linear: scale to the second-tallest bin, since one bin (air, background) usually dwarfs the rest.
      const sorted = [...counts].sort((a, b) => b - a);
      const top = this.log ? Math.log1p(sorted[0]) : sorted[1] || sorted[0] || 1;
      const bw = (w - 2 * PAD) / counts.length;
      g.fillStyle = "rgba(150, 160, 175, 0.45)";
      counts.forEach((n, i) => {
        const f = Math.min(1, (this.log ? Math.log1p(n) : n) / (top || 1));
        const bh = f * (h - 2 * PAD);
        g.fillRect(PAD + i * bw, h - PAD - bh, Math.max(1, bw - 0.3), bh);
      });
    }
    const pts = this.curvePoints(w, h);
    g.beginPath();
    g.moveTo(pts[0][0], h - PAD);
    for (const [x, y] of pts) g.lineTo(x, y);
    g.lineTo(pts[pts.length - 1][0], h - PAD);
    g.closePath();
    g.globalAlpha = 0.35;
    g.fillStyle = grad;
    g.fill();
    g.globalAlpha = 1;
  }

  /** The opacity function over the range as screen points (a step is a vertical edge). */
  curvePoints(w, h) {
    return vertices(this.tf.opacity, ...this.range).map(([v, a]) => [this.xOf(v, w), this.yOf(a, h)]);
  }

  drawCurve() {
    const { svg } = this.els;
    const { w, h } = this.size();
    svg.setAttribute("viewBox", `0 0 ${w} ${h}`);
    svg.replaceChildren();
    const line = document.createElementNS(SVG, "polyline");
    line.setAttribute("points", this.curvePoints(w, h).map((p) => p.join(",")).join(" "));
    line.setAttribute("class", "tf-line");
    svg.append(line);
    this.tf.opacity.forEach(([v, a], n) => {
      const dot = document.createElementNS(SVG, "circle");
      dot.setAttribute("cx", this.xOf(v, w));
      dot.setAttribute("cy", this.yOf(a, h));
      dot.setAttribute("r", 5);
      const sel = this.selected?.kind === "opacity" && this.selected.index === n;
      dot.setAttribute("class", "tf-point" + (sel ? " selected" : ""));
      dot.dataset.index = String(n);
      dot.dataset.testid = "tf-point";
      const c = colourAt(this.tf.color, v);
      dot.setAttribute("fill", hexOf(...c));
      const tip = document.createElementNS(SVG, "title");
      tip.textContent = `value ${+v.toPrecision(5)}, opacity ${a.toFixed(3)}`;
      dot.append(tip);
      svg.append(dot);
    });
  }

  drawBar() {
    const { bar, stops } = this.els;
    const w = bar.getBoundingClientRect().width || 1;
    const [lo, hi] = this.range;
    const parts = vertices(this.tf.color, lo, hi)
      .map(([v, r, g, b]) => `${hexOf(r, g, b)} ${((this.xOf(v, w) / w) * 100).toFixed(3)}%`);
    bar.style.background = `linear-gradient(to right, ${parts.join(", ")})`;
    stops.replaceChildren();
    this.tf.color.forEach(([v, r, g, b], n) => {
      const m = document.createElement("div");
      const sel = this.selected?.kind === "color" && this.selected.index === n;
      m.className = "tf-stop" + (sel ? " selected" : "");
      m.dataset.index = String(n);
      m.style.left = `${Math.max(0, Math.min(w, this.xOf(v, w)))}px`;
      m.style.background = hexOf(r, g, b);
      m.title = `value ${+v.toPrecision(5)}: click for the colour, drag to move, double-click to remove`;
      stops.append(m);
    });
  }
}
