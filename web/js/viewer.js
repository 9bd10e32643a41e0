// viewer.js: the 3D view. Shows the rendered frame, owns the orbit camera, and schedules render requests.
//
// Scheduling, the heart of responsiveness on a slow renderer (scheduler.js: one request in flight, the
// newest state next; states in between are dropped, not queued):
// * Every change (camera, transfer function, controls) bumps `version` and pumps the scheduler.
// * While the user interacts (a pointer is down, or a change came less than SETTLE_MS ago) frames are
//   "interactive": the Scene says `quality: "interactive"` and the service chooses what that means (a
//   coarser default step, fewer rays upscaled on the server); the page only picks `resolution_scale`,
//   adaptively, so interactive frames take about INTERACTIVE_TARGET_MS. The frame keeps its size: the
//   response's X-Render-Size says how many rays were cast. JPEG while interacting.
// * Once things are quiet, one "still" frame (the exact frame, PNG) follows. Only a still carries the
//   controls' `estimate_error` (the service draws a second, finer frame for it); its X-Error-Estimate shows
//   beside the render time, and nothing shows there for a frame that did not ask.
// * A still request in flight is aborted as soon as the next change arrives: it is stale, and waiting for
//   it would stall the interactive frames.
// The overlay canvas draws the slice planes, projected with the camera of the frame on screen (not the
// current one), so outlines and picture always agree.

import * as api from "./api.js";
import { attachGestures, OrbitCamera } from "./camera.js";
import { cameraBasis, directionLetter, projectToFrame, scale, worldBounds } from "./geometry.js";
import { LatestScheduler } from "./scheduler.js";

const SETTLE_MS = 220;
// A new volume's first frame also uploads its texture (seconds for a large volume on a CPU renderer):
// after this long without it, the view says what is going on instead of staying black.
const FIRST_FRAME_NOTE_MS = 700;
const INTERACTIVE_TARGET_MS = 100;
// The Scene's bounds for resolution_scale (server/api/schemas.py) and the service's own interactive default.
export const MIN_SCALE = 0.125;
export const MAX_SCALE = 1;
const START_SCALE = 0.5;
// by the plane's normal: axial (z) red, coronal (y) green, sagittal (x) yellow, as 3D Slicer
const PLANE_COLOURS = { z: "#e0554f", y: "#5fbf6a", x: "#e8c547" };

/** The next interactive resolution scale after a frame that took `ms` at `scale`: the ray count (scale
 * squared) goes with the time, so scale by sqrt(target / ms), by at most x1.25 up or x0.8 down per frame
 * (one slow frame, say a texture upload, should not throw the size away), within the Scene's bounds. */
export function nextScale(scale, ms) {
  if (!(ms > 0)) return scale;
  const f = Math.max(0.8, Math.min(1.25, Math.sqrt(INTERACTIVE_TARGET_MS / ms)));
  return +Math.max(MIN_SCALE, Math.min(MAX_SCALE, scale * f)).toFixed(3);
}

/** An error estimate for the read-out: three significant digits, exponent form below 1e-3. */
export function formatError(x) {
  if (!Number.isFinite(x)) return String(x);
  return x !== 0 && Math.abs(x) < 1e-3 ? x.toExponential(2) : String(+x.toPrecision(3));
}

export class Viewer {
  /**
   * els: {container, frame (img), overlay (canvas), renderTime, errorEstimate, frameInfo, message}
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
    this.shown = null; // {version, quality, scene, blob, result}
    this.failedVersion = -1;
    this.pointerDown = false;
    this.settleTimer = null;
    this.resolutionScale = START_SCALE; // of interactive frames, adapted to INTERACTIVE_TARGET_MS
    this.planes = {}; // {x, y, z}: the slice planes' world coordinates (mm), drawn on the overlay
    this.showPlanes = true;
    this.frameTimes = []; // recent interactive render times (ms), for the status line and tests
    this.scheduler = new LatestScheduler({
      take: () => this.nextJob(),
      done: (job, result) => this.show({ ...job, result }),
      failed: (job, err) => {
        this.failedVersion = job.version;
        this.message(err.status === 404 && /Not Found/.test(err.detail)
          ? "this service has no render endpoint (POST /volumes/{id}/render) yet"
          : `render refused: ${err.detail || err.message}`);
      },
      busy: (job, err) => this.message(`${err.detail} (retrying)`),
      activity: (busy) => {
        if (busy) this.els.container.dataset.busy = "true";
        else delete this.els.container.dataset.busy;
      },
    });

    attachGestures(els.container, this.camera, {
      onStart: () => this.beginInteraction(),
      onChange: () => this.changed(),
      onEnd: () => this.endInteraction(),
    });
    new ResizeObserver(() => this.volume && this.changed()).observe(els.container);
  }

  setVolume(meta) {
    this.scheduler.abort();
    this.volume = meta;
    this.shown = null;
    this.message("");
    clearTimeout(this.firstFrameTimer);
    this.firstFrameTimer = setTimeout(() => {
      if (this.volume !== meta || this.shown) return;
      const mib = (meta.bytes / 2 ** 20).toFixed(meta.bytes < 10 * 2 ** 20 ? 1 : 0);
      this.message(`preparing ${meta.name}: the first frame uploads its ${mib} MiB to the renderer…`, "info");
    }, FIRST_FRAME_NOTE_MS);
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
    if (this.scheduler.current?.quality === "still") this.scheduler.abort();
    this.restartSettle();
    this.scheduler.pump();
  }

  restartSettle() {
    clearTimeout(this.settleTimer);
    this.settleTimer = setTimeout(() => {
      this.settleTimer = null;
      this.scheduler.pump();
    }, SETTLE_MS);
  }

  get interacting() {
    return this.pointerDown || this.settleTimer !== null;
  }

  /** The request that brings the view up to date, or null when the frame on screen is current. */
  nextJob() {
    if (!this.volume || this.failedVersion === this.version) return null;
    const quality = this.interacting ? "interactive" : "still";
    const s = this.shown;
    if (s && s.version === this.version && (s.quality === "still" || quality === "interactive")) return null;
    const scene = this.scene(quality);
    const id = this.volume.id;
    return { quality, version: this.version, scene, run: (signal) => api.render(id, scene, signal) };
  }

  /** The full render request for the current state. */
  scene(quality) {
    const { width, height } = this.frameSize();
    const scene = { ...this.sceneOptions(), width, height, camera: this.camera.toContract(),
      format: quality === "still" ? "png" : "jpeg" };
    if (quality === "interactive") {
      scene.quality = "interactive";
      scene.resolution_scale = this.resolutionScale;
      delete scene.estimate_error; // it would double the cost of a frame that is replaced in 100 ms
    }
    return scene;
  }

  frameSize() {
    const c = this.els.container;
    const dpr = window.devicePixelRatio || 1;
    const w = Math.max(16, c.clientWidth * dpr);
    const h = Math.max(16, c.clientHeight * dpr);
    const fit = Math.min(1, this.maxSize / Math.max(w, h));
    return { width: Math.max(16, Math.round(w * fit)), height: Math.max(16, Math.round(h * fit)) };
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
    const cast = result.renderSize ?? [result.width, result.height];
    ds.renderSize = `${cast[0]}x${cast[1]}`;
    this.shown = { ...frame, blob: result.blob };
    const ms = result.renderMs ?? result.wallMs;
    if (quality === "interactive") {
      this.frameTimes = [...this.frameTimes.slice(-29), ms];
      if (scene.resolution_scale === this.resolutionScale) this.resolutionScale = nextScale(this.resolutionScale, ms);
    }
    this.els.renderTime.textContent = result.renderMs === null ? "–" : `${result.renderMs.toFixed(0)} ms`;
    this.showErrorEstimate(result.errorEstimate, result.estimateMs);
    const rays = cast[0] !== result.width ? ` (${cast[0]}×${cast[1]} rays)` : "";
    this.els.frameInfo.textContent = `${result.width}×${result.height}${rays} ${result.format} · ${(result.bytes / 1024).toFixed(1)} kB`
      + (result.sampleDistance ? ` · step ${+result.sampleDistance.toPrecision(3)}` : "")
      + ` · ${quality}`;
    this.message("");
    this.drawOverlay();
    this.onFrame(result, quality);
  }

  /** The frame's X-Error-Estimate beside the render time (data-rmse / data-max: the numbers as read);
   * hidden for a frame that did not ask for one. */
  showErrorEstimate(est, ms) {
    const el = this.els.errorEstimate;
    el.hidden = !est;
    el.textContent = est ? `RMSE ${formatError(est.rmse)}, max ${formatError(est.max)}` : "";
    const cost = ms === null ? "" : ` (its second frame took ${ms.toFixed(0)} ms)`;
    el.title = est ? `estimated error against the converged frame${cost}` : "";
    if (est) Object.assign(el.dataset, { rmse: String(est.rmse), max: String(est.max) });
    else {
      delete el.dataset.rmse;
      delete el.dataset.max;
    }
  }

  /** A line over the view: kind "error" (a refusal) or "info" (a wait); empty text hides it. */
  message(text, kind = "error") {
    const m = this.els.message;
    m.textContent = text;
    m.hidden = !text;
    m.dataset.kind = kind;
    m.classList.toggle("info", kind === "info");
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
    // Each slice plane's cut through the world bounding box (the planes are world-axis-aligned).
    const { lo, hi } = worldBounds(this.volume);
    const quad = (a, c) => {
      const [u, v] = [0, 1, 2].filter((b) => b !== a);
      return [[lo[u], lo[v]], [hi[u], lo[v]], [hi[u], hi[v]], [lo[u], hi[v]]].map(([pu, pv]) => {
        const p = [0, 0, 0];
        [p[a], p[u], p[v]] = [c, pu, pv];
        return p;
      });
    };
    this.drawLetters(g, camera, canvas.width, canvas.height, dpr);
    if (!this.showPlanes) return;
    g.lineWidth = 1.5 * dpr;
    for (const [axis, c] of Object.entries(this.planes)) {
      const pts = quad("xyz".indexOf(axis), c).map((p) => projectToFrame(camera, p, width, height));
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
