// camera.js: the orbit camera of the 3D view and the pointer gestures that drive it.
//
// A turntable around the world's superior axis (+z, the contract's default up for medical data): azimuth
// turns about z, elevation tilts towards the poles (kept inside +-89 degrees so `up = +z` never becomes
// parallel to the view direction, which the contract refuses). The camera looks at `target` from
// `distance`; the orthographic height is the perspective view's height at the target, so switching
// projection keeps the framing.
//
// Gestures (pointer events, so mouse, pen and touch alike): one pointer orbits; shift-drag, right-drag or
// middle-drag pans; the wheel or a two-finger pinch zooms; two fingers also pan.

import { add, cross, deg, norm, normalize, rad, scale, sub, worldBounds } from "./geometry.js";

const ORBIT_DEG_PER_PX = 0.4;
const MAX_ELEVATION = 89;

export class OrbitCamera {
  constructor() {
    this.target = [0, 0, 0];
    this.distance = 1;
    this.radius = 1;
    this.azimuth = 90; // degrees from +x towards +y: 90 = the eye on the anterior (+y) side
    this.elevation = 0;
    this.projection = "perspective";
    this.fov_deg = 30;
    this.home = null;
  }

  /** Frame a volume's world bounding box: from anterior (+y) towards its centre, up = +z. */
  frame(meta) {
    const { centre, radius } = worldBounds(meta);
    this.radius = radius;
    this.home = { target: centre, distance: (1.08 * radius) / Math.sin(rad(this.fov_deg) / 2) };
    this.reset();
  }

  reset() {
    if (!this.home) return;
    this.target = [...this.home.target];
    this.distance = this.home.distance;
    this.azimuth = 90;
    this.elevation = 0;
  }

  /** Unit vector from the target to the eye. */
  eyeDirection() {
    const az = rad(this.azimuth);
    const el = rad(this.elevation);
    return [Math.cos(el) * Math.cos(az), Math.cos(el) * Math.sin(az), Math.sin(el)];
  }

  basis() {
    const forward = scale(this.eyeDirection(), -1);
    const right = normalize(cross(forward, [0, 0, 1]));
    return { forward, right, up: cross(right, forward) };
  }

  /** World units per screen pixel at the target, for a view `heightPx` pixels tall. */
  worldPerPixel(heightPx) {
    return (2 * this.distance * Math.tan(rad(this.fov_deg) / 2)) / Math.max(1, heightPx);
  }

  orbit(dx, dy) {
    // Dragging right turns the object right (the eye moves the other way round).
    this.azimuth = (this.azimuth - dx * ORBIT_DEG_PER_PX) % 360;
    this.elevation = Math.max(-MAX_ELEVATION, Math.min(MAX_ELEVATION, this.elevation + dy * ORBIT_DEG_PER_PX));
  }

  /** Move the scene with the pointer: (dx, dy) screen pixels, y down. */
  pan(dx, dy, heightPx) {
    const { right, up } = this.basis();
    const w = this.worldPerPixel(heightPx);
    this.target = add(this.target, add(scale(right, -dx * w), scale(up, dy * w)));
  }

  /** factor < 1 moves closer. */
  zoom(factor) {
    this.distance = Math.max(0.02 * this.radius, Math.min(50 * this.radius, this.distance * factor));
  }

  /** Take a contract camera (a saved scene): eye, target, projection. The turntable's up is +z, so a
   * camera with another up is seen from the same eye with +z up. */
  setContract(cam) {
    const d = sub(cam.position, cam.target);
    const r = norm(d);
    if (!(r > 0)) return;
    this.target = [...cam.target];
    this.distance = r;
    this.azimuth = deg(Math.atan2(d[1], d[0]));
    this.elevation = Math.max(-MAX_ELEVATION, Math.min(MAX_ELEVATION, deg(Math.asin(d[2] / r))));
    this.projection = cam.projection === "orthographic" ? "orthographic" : "perspective";
    if (cam.fov_deg > 0 && cam.fov_deg < 180) this.fov_deg = cam.fov_deg;
  }

  /** The contract's camera object. */
  toContract() {
    const position = add(this.target, scale(this.eyeDirection(), this.distance));
    const cam = { position, target: [...this.target], up: [0, 0, 1], projection: this.projection, fov_deg: this.fov_deg };
    if (this.projection === "orthographic") cam.ortho_height = 2 * this.distance * Math.tan(rad(this.fov_deg) / 2);
    return cam;
  }
}

/**
 * Drive `camera` from pointer events on `el`. handlers: onStart() when a gesture begins, onChange() after
 * each camera change, onEnd() when the last pointer lifts.
 */
export function attachGestures(el, camera, { onStart, onChange, onEnd }) {
  const pointers = new Map(); // pointerId -> {x, y}
  let mode = null; // "orbit" | "pan" | "touch"
  let pinch = null; // {dist, mid} of the two touching pointers

  const twoFinger = () => {
    const [a, b] = [...pointers.values()];
    return { dist: Math.hypot(a.x - b.x, a.y - b.y), mid: { x: (a.x + b.x) / 2, y: (a.y + b.y) / 2 } };
  };

  el.addEventListener("contextmenu", (e) => e.preventDefault());
  el.addEventListener("pointerdown", (e) => {
    el.setPointerCapture(e.pointerId);
    pointers.set(e.pointerId, { x: e.clientX, y: e.clientY });
    if (pointers.size === 1) {
      mode = e.shiftKey || e.button === 1 || e.button === 2 ? "pan" : "orbit";
      onStart();
    } else if (pointers.size === 2) {
      mode = "touch";
      pinch = twoFinger();
    }
    e.preventDefault();
  });
  el.addEventListener("pointermove", (e) => {
    const p = pointers.get(e.pointerId);
    if (!p) return;
    const dx = e.clientX - p.x;
    const dy = e.clientY - p.y;
    p.x = e.clientX;
    p.y = e.clientY;
    if (mode === "touch" && pointers.size >= 2) {
      const now = twoFinger();
      if (now.dist > 0 && pinch.dist > 0) camera.zoom(pinch.dist / now.dist);
      camera.pan(now.mid.x - pinch.mid.x, now.mid.y - pinch.mid.y, el.clientHeight);
      pinch = now;
    } else if (mode === "pan") {
      camera.pan(dx, dy, el.clientHeight);
    } else if (mode === "orbit") {
      camera.orbit(dx, dy);
    } else {
      return;
    }
    if (dx || dy || mode === "touch") onChange();
  });
  const lift = (e) => {
    if (!pointers.delete(e.pointerId)) return;
    if (pointers.size === 1 && mode === "touch") mode = "orbit"; // the remaining finger keeps orbiting
    if (pointers.size === 0) {
      mode = null;
      onEnd();
    }
  };
  el.addEventListener("pointerup", lift);
  el.addEventListener("pointercancel", lift);
  el.addEventListener(
    "wheel",
    (e) => {
      e.preventDefault();
      const px = e.deltaMode === 1 ? e.deltaY * 16 : e.deltaY;
      camera.zoom(Math.exp(px * 0.0015));
      onStart();
      onChange();
      onEnd();
    },
    { passive: false },
  );
}
