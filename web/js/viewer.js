// viewer.js: the 3D view. Shows the rendered frame, owns the orbit camera, and schedules render requests.
//
// Scheduling, the heart of responsiveness on a slow renderer:
// * Every change (camera, transfer function, controls) bumps `version` and calls pump().
// * At most ONE request is in flight. When it returns, pump() sends the NEWEST state; the states in
//   between were never sent (dropped, not queued), so the view follows the mouse without a backlog.
// * While the user interacts (a pointer is down, or a change came less than SETTLE_MS ago) frames are
//   "interactive": smaller (adaptively scaled towards INTERACTIVE_TARGET_MS), a doubled sample distance,
//   JPEG. Once things are quiet, one "still" frame follows at full size, the chosen step, PNG.
// * A still request in flight is aborted (AbortController) as soon as the next change arrives: it is
//   stale, and waiting for it would stall the interactive frames.
// The overlay canvas draws the slice planes, projected with the camera of the frame on screen (not the
// current one), so outlines and picture always agree.

import * as api from "./api.js";
import { attachGestures, OrbitCamera } from "./camera.js";
import { cameraBasis, directionLetter, indexToWorld, projectToFrame, scale } from "./geometry.js";

const SETTLE_MS = 220;
const INTERACTIVE_TARGET_MS = 100;
const BUSY_RETRY_MS = 1000;
const PLANE_COLOURS = { k: "#e0554f", j: "#5fbf6a", i: "#e8c547" }; // axial red, coronal green, sagittal yellow (as 3D Slicer)

export class Viewer {
  /**
   * els: {container, frame (img), overlay (canvas), renderTime, frameInfo, message}
   * options: {sceneOptions() -> the scene fields besides camera/size/format, maxSize, onFrame(result)}
   */
  constructor(els, { sceneOptions, maxSize = 768, onFrame = () => {} }) {
    this.els = els;
    this.sceneOptions = sceneOptions;
    this.maxSize = maxSize;
    this.onFrame = onFrame;
    this.camera = new OrbitCamera();
    this.volume = null;
    this.version = 0;
    this.inflight = null; // {quality, version, controller}
    this.shown = null; // {version, quality, scene, blob, result}
    this.failedVersion = -1;
    this.backoffUntil = 0;
    this.pointerDown = false;
    this.settleTimer = null;
    this.interactiveScale = 0.5;
    this.interactiveStep = 2; // interactive sample distance = this x the still one
    this.stillDistance = null; // X-Sample-Distance of the last still frame (the service's default step)
    this.planes = {}; // axis -> index, drawn on the overlay
    this.showPlanes = true;
    this.frameTimes = []; // recent interactive render times (ms), for the status line and tests

    attachGestures(els.container, this.camera, {
      onStart: () => this.beginInteraction(),
      onChange: () => this.changed(),
      onEnd: () => this.endInteraction(),
    });
    new ResizeObserver(() => this.volume && this.changed()).observe(els.container);
  }

  setVolume(meta) {
    this.abortInflight();
    this.volume = meta;
    this.stillDistance = null;
    this.shown = null;
    this.camera.frame(meta);
    this.changed();
  }

  resetCamera() {
    this.camera.reset();
    this.changed();
  }

  setProjection(projection, fovDeg) {
    this.camera.projection = projection;
    this.camera.fov_deg = fovDeg;
    this.changed();
  }

  /** A gesture began (pointer down on the frame, a drag in the TF editor): interactive frames until it ends. */
  beginInteraction() {
    this.pointerDown = true;
  }

  endInteraction() {
    this.pointerDown = false;
    this.restartSettle();
  }

  /** Something that changes the picture happened. */
  changed() {
    this.version += 1;
    if (this.inflight?.quality === "still") this.abortInflight();
    this.restartSettle();
    this.pump();
  }

  restartSettle() {
    clearTimeout(this.settleTimer);
    this.settleTimer = setTimeout(() => {
      this.settleTimer = null;
      this.pump();
    }, SETTLE_MS);
  }

  abortInflight() {
    if (!this.inflight) return;
    this.inflight.controller.abort();
    this.inflight = null;
  }

  get interacting() {
    return this.pointerDown || this.settleTimer !== null;
  }

  pump() {
    if (!this.volume || this.inflight || this.failedVersion === this.version) return;
    if (performance.now() < this.backoffUntil) return;
    const quality = this.interacting ? "interactive" : "still";
    const s = this.shown;
    if (s && s.version === this.version && (s.quality === "still" || quality === "interactive")) return;
    this.send(quality);
  }

  send(quality) {
    const version = this.version;
    const scene = this.scene(quality);
    const controller = new AbortController();
    const volumeId = this.volume.id;
    this.inflight = { quality, version, controller };
    this.els.container.dataset.busy = "true";
    api
      .render(volumeId, scene, controller.signal)
      .then((result) => {
        if (this.inflight?.controller !== controller) return; // superseded meanwhile
        this.inflight = null;
        this.show({ version, quality, scene, result });
      })
      .catch((err) => {
        if (this.inflight?.controller === controller) this.inflight = null;
        if (api.isAbort(err)) return;
        if (err.status === 503) {
          // The service is busy (its render queue is full): try again shortly, with the newest state.
          this.message(`${err.detail} (retrying)`);
          this.backoffUntil = performance.now() + BUSY_RETRY_MS;
          setTimeout(() => this.pump(), BUSY_RETRY_MS);
          return;
        }
        this.failedVersion = version;
        this.message(err.status === 404 && /Not Found/.test(err.detail)
          ? "this service has no render endpoint (POST /volumes/{id}/render) yet"
          : `render refused: ${err.detail}`);
      })
      .finally(() => {
        if (!this.inflight) delete this.els.container.dataset.busy;
        this.pump();
      });
  }

  /** The full render request for the current state. */
  scene(quality) {
    const o = this.sceneOptions();
    const { width, height } = this.frameSize(quality);
    const scene = { ...o, width, height, camera: this.camera.toContract(), format: quality === "still" ? "png" : "jpeg" };
    if (quality === "interactive") {
      const minSpacing = Math.min(...this.volume.spacing);
      const base = o.sample_distance ?? this.stillDistance ?? 0.5 * minSpacing;
      scene.sample_distance = this.interactiveStep * base;
    }
    return scene;
  }

  frameSize(quality) {
    const c = this.els.container;
    const dpr = window.devicePixelRatio || 1;
    let w = Math.max(16, c.clientWidth * dpr);
    let h = Math.max(16, c.clientHeight * dpr);
    const fit = Math.min(1, this.maxSize / Math.max(w, h));
    const s = fit * (quality === "still" ? 1 : this.interactiveScale);
    w = Math.max(16, Math.round(w * s));
    h = Math.max(16, Math.round(h * s));
    return { width: w, height: h };
  }

  show(frame) {
    const { result, quality, scene } = frame;
    const old = this.els.frame.src;
    this.els.frame.src = URL.createObjectURL(result.blob);
    if (old.startsWith("blob:")) setTimeout(() => URL.revokeObjectURL(old), 1000);
    const ds = this.els.frame.dataset;
    ds.version = String(frame.version);
    ds.quality = quality;
    ds.format = result.format;
    ds.size = `${result.width}x${result.height}`;
    this.shown = { ...frame, blob: result.blob };
    const ms = result.renderMs ?? result.wallMs;
    if (quality === "still") {
      if (scene.sample_distance == null && result.sampleDistance) this.stillDistance = result.sampleDistance;
    } else {
      this.frameTimes = [...this.frameTimes.slice(-29), ms];
      // Aim interactive frames at the target time. Image area scales the cost, so shrink the frame first
      // (blur in motion is hardly seen); only at the smallest size coarsen the step, up to 4x the still's.
      if (ms > INTERACTIVE_TARGET_MS * 1.3) {
        if (this.interactiveScale > 0.25) this.interactiveScale = Math.max(0.25, this.interactiveScale * 0.85);
        else this.interactiveStep = Math.min(4, this.interactiveStep * 1.25);
      } else if (ms < INTERACTIVE_TARGET_MS * 0.6) {
        if (this.interactiveStep > 2) this.interactiveStep = Math.max(2, this.interactiveStep / 1.25);
        else this.interactiveScale = Math.min(1, this.interactiveScale * 1.12);
      }
    }
    this.els.renderTime.textContent = result.renderMs === null ? "–" : `${result.renderMs.toFixed(0)} ms`;
    this.els.frameInfo.textContent = `${result.width}×${result.height} ${result.format} · ${(result.bytes / 1024).toFixed(1)} kB`
      + (result.sampleDistance ? ` · step ${+result.sampleDistance.toPrecision(3)}` : "")
      + ` · ${quality}`;
    this.message("");
    this.drawOverlay();
    this.onFrame(result, quality);
  }

  message(text) {
    this.els.message.textContent = text;
    this.els.message.hidden = !text;
  }

  setPlanes(planes) {
    this.planes = { ...planes };
    this.drawOverlay();
  }

  drawOverlay() {
    const canvas = this.els.overlay;
    const dpr = window.devicePixelRatio || 1;
    const cw = this.els.container.clientWidth;
    const chh = this.els.container.clientHeight;
    canvas.width = Math.round(cw * dpr);
    canvas.height = Math.round(chh * dpr);
    const g = canvas.getContext("2d");
    g.clearRect(0, 0, canvas.width, canvas.height);
    const s = this.shown;
    if (!s || !this.volume) return;
    const { camera, width, height } = s.scene;
    const k = canvas.width / width;
    const [nx, ny, nz] = this.volume.dims;
    const quad = {
      k: (n) => [[0, 0, n], [nx - 1, 0, n], [nx - 1, ny - 1, n], [0, ny - 1, n]],
      j: (n) => [[0, n, 0], [nx - 1, n, 0], [nx - 1, n, nz - 1], [0, n, nz - 1]],
      i: (n) => [[n, 0, 0], [n, ny - 1, 0], [n, ny - 1, nz - 1], [n, 0, nz - 1]],
    };
    this.drawLetters(g, camera, canvas.width, canvas.height, dpr);
    if (!this.showPlanes) return;
    g.lineWidth = 1.5 * dpr;
    for (const [axis, index] of Object.entries(this.planes)) {
      const pts = quad[axis](index).map((ijk) => projectToFrame(camera, indexToWorld(this.volume, ijk), width, height));
      if (pts.some((p) => p === null)) continue;
      g.strokeStyle = PLANE_COLOURS[axis];
      g.globalAlpha = 0.85;
      g.beginPath();
      pts.forEach((p, n) => (n ? g.lineTo(p.u * k, p.v * k) : g.moveTo(p.u * k, p.v * k)));
      g.closePath();
      g.stroke();
    }
  }

  /** Patient-direction letters at the edges of the view (R/L, A/P, S/I of the screen axes). */
  drawLetters(g, camera, w, h, dpr) {
    const { right, up } = cameraBasis(camera);
    g.font = `${11 * dpr}px system-ui, sans-serif`;
    g.fillStyle = "rgba(240, 198, 116, 0.9)";
    g.textAlign = "center";
    g.textBaseline = "middle";
    const m = 12 * dpr;
    g.fillText(directionLetter(up), w / 2, m);
    g.fillText(directionLetter(scale(up, -1)), w / 2, h - m);
    g.fillText(directionLetter(scale(right, -1)), m, h / 2);
    g.fillText(directionLetter(right), w - m, h / 2);
  }

  /** The current frame as PNG: the one on screen when it is a still PNG of the current state, else a fresh one. */
  async pngBlob() {
    const s = this.shown;
    if (s && s.version === this.version && s.result.format === "png") return s.blob;
    return (await api.render(this.volume.id, this.scene("still"))).blob;
  }

  /** What a script needs to reproduce the view: the endpoint and the exact body. */
  sceneRequest() {
    return { method: "POST", path: `/volumes/${this.volume.id}/render`, volume: this.volume.name, scene: this.scene("still") };
  }
}
