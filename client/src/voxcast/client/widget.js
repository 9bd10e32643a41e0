// widget.js: the browser side of voxcast.client.Viewer (anywidget). It renders frames by POSTing the
// scene to the service itself (CORS), so pixels never pass through the kernel.
//
// Model state (widget.py): url, token, volume_id, scene (the contract's Scene as JSON), presets
// [[key, name]], preset, interactive_format, status. The camera is changed here during a gesture and
// written back to `scene` when the gesture ends, so the Python attribute follows each drag.
//
// Request policy (as the service's web page): at most one render in flight; a state that changes while
// one is out is kept and sent when it returns (only the newest); during a gesture frames are
// `quality: "interactive"` in `interactive_format`, and a still frame in the scene's format (PNG when
// that is npy, which a browser cannot show) follows the gesture's end. A 503 is retried after its
// Retry-After.
//
// Orbit: horizontal drags turn the eye about the camera's `up` through the target, vertical drags tilt it
// about the camera's right axis, stopping 1 degree short of `up` (the contract refuses a view along up).

const ORBIT_DEG_PER_PX = 0.4;
const MIN_POLAR_DEG = 1;

const sub = (a, b) => [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
const add = (a, b) => [a[0] + b[0], a[1] + b[1], a[2] + b[2]];
const scale = (a, s) => [a[0] * s, a[1] * s, a[2] * s];
const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
const cross = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
const norm = (a) => Math.hypot(a[0], a[1], a[2]);
const normalize = (a) => scale(a, 1 / norm(a));
const rad = (d) => (d * Math.PI) / 180;

/** Rodrigues: v turned by `deg` about the unit vector k. */
function rotate(v, k, deg) {
  const t = rad(deg);
  return add(add(scale(v, Math.cos(t)), scale(cross(k, v), Math.sin(t))), scale(k, dot(k, v) * (1 - Math.cos(t))));
}

function orbit(cam, dx, dy) {
  const up = normalize(cam.up);
  let eye = sub(cam.position, cam.target);
  eye = rotate(eye, up, -dx * ORBIT_DEG_PER_PX); // dragging right turns the object right
  const right = normalize(cross(scale(eye, -1), up));
  const polar = (Math.acos(Math.max(-1, Math.min(1, dot(normalize(eye), up)))) * 180) / Math.PI;
  const tilt = Math.max(MIN_POLAR_DEG - polar, Math.min(180 - MIN_POLAR_DEG - polar, dy * ORBIT_DEG_PER_PX));
  eye = rotate(eye, right, tilt);
  return { ...cam, position: add(cam.target, eye) };
}

function viewHeight(cam) {
  if (cam.projection === "orthographic") return cam.ortho_height;
  return 2 * norm(sub(cam.position, cam.target)) * Math.tan(rad(cam.fov_deg ?? 30) / 2);
}

function pan(cam, dx, dy, heightPx) {
  const forward = normalize(sub(cam.target, cam.position));
  const right = normalize(cross(forward, cam.up));
  const trueUp = cross(right, forward);
  const w = viewHeight(cam) / Math.max(1, heightPx);
  const shift = add(scale(right, -dx * w), scale(trueUp, dy * w));
  return { ...cam, position: add(cam.position, shift), target: add(cam.target, shift) };
}

function zoom(cam, factor) {
  const eye = sub(cam.position, cam.target);
  const out = { ...cam, position: add(cam.target, scale(eye, factor)) };
  if (cam.projection === "orthographic") out.ortho_height = cam.ortho_height * factor;
  return out;
}

/** JSON with sorted keys and no nulls: the kernel's echo of a scene compares equal to what was sent. */
function canon(value) {
  return JSON.stringify(value, (_, v) =>
    v && typeof v === "object" && !Array.isArray(v)
      ? Object.fromEntries(Object.keys(v).sort().filter((k) => v[k] !== null).map((k) => [k, v[k]]))
      : v,
  );
}

async function detailOf(resp) {
  try {
    const body = await resp.json();
    if (typeof body.detail === "string") return body.detail;
  } catch {
    /* not JSON */
  }
  return resp.statusText || "request failed";
}

function render({ model, el }) {
  const root = document.createElement("div");
  root.className = "voxcast-viewer";
  const img = document.createElement("img");
  img.className = "voxcast-frame";
  img.draggable = false;
  img.alt = "voxcast frame";
  img.dataset.frames = "0";
  const bar = document.createElement("div");
  bar.className = "voxcast-bar";
  const picker = document.createElement("select");
  picker.className = "voxcast-preset";
  const status = document.createElement("span");
  status.className = "voxcast-status";
  bar.append(picker, status);
  root.append(img, bar);
  el.append(root);

  let scene = model.get("scene");
  let inFlight = false;
  let pending = null; // the newest body waiting for the one in flight
  let lastStill = null; // JSON of the last still requested, so an echo of our own write is not re-rendered
  let objectUrl = null;

  const size = () => {
    img.style.width = `${scene.width}px`;
    img.style.height = `${scene.height}px`;
  };
  size();

  function body(interactive) {
    if (interactive) return { ...scene, quality: "interactive", format: model.get("interactive_format") };
    return { ...scene, format: scene.format === "npy" ? "png" : scene.format };
  }

  function setStatus(text) {
    status.textContent = text;
    model.set("status", text);
    model.save_changes();
  }

  async function send(b) {
    if (inFlight) {
      pending = b;
      return;
    }
    inFlight = true;
    img.dataset.busy = "1";
    try {
      for (;;) {
        const headers = { "Content-Type": "application/json" };
        const token = model.get("token");
        if (token) headers.Authorization = `Bearer ${token}`;
        const url = `${model.get("url")}/volumes/${encodeURIComponent(model.get("volume_id"))}/render`;
        const resp = await fetch(url, { method: "POST", headers, body: JSON.stringify(b) });
        if (resp.status === 503 && !pending) {
          const wait = Number(resp.headers.get("Retry-After") || 1);
          await new Promise((r) => setTimeout(r, 1000 * (Number.isFinite(wait) ? wait : 1)));
          continue;
        }
        if (!resp.ok) {
          setStatus(`${resp.status}: ${await detailOf(resp)}`);
          break;
        }
        const blob = await resp.blob();
        const next = URL.createObjectURL(blob);
        await new Promise((resolve) => {
          img.onload = resolve;
          img.onerror = resolve;
          img.src = next;
        });
        if (objectUrl) URL.revokeObjectURL(objectUrl);
        objectUrl = next;
        img.dataset.frames = String(Number(img.dataset.frames) + 1);
        img.dataset.quality = b.quality ?? "still";
        img.dataset.camera = JSON.stringify(b.camera);
        const ms = (resp.headers.get("Server-Timing") || "").match(/render;dur=([\d.]+)/);
        setStatus(`${b.quality ?? "still"} ${b.width}x${b.height}${ms ? `, ${Math.round(Number(ms[1]))} ms` : ""}`);
        break;
      }
    } catch (err) {
      setStatus(`cannot reach ${model.get("url")}: ${err.message} (is this origin in VOXCAST_CORS_ORIGINS?)`);
    } finally {
      inFlight = false;
      const next = pending;
      pending = null;
      if (next) send(next);
      else delete img.dataset.busy;
    }
  }

  function still() {
    lastStill = canon(scene);
    send(body(false));
  }

  // gestures: one pointer orbits, shift / right / middle button pans, the wheel zooms
  let drag = null;
  img.addEventListener("contextmenu", (e) => e.preventDefault());
  img.addEventListener("pointerdown", (e) => {
    img.setPointerCapture(e.pointerId);
    drag = { x: e.clientX, y: e.clientY, pan: e.shiftKey || e.button === 1 || e.button === 2 };
    e.preventDefault();
  });
  img.addEventListener("pointermove", (e) => {
    if (!drag) return;
    const dx = e.clientX - drag.x;
    const dy = e.clientY - drag.y;
    if (!dx && !dy) return;
    drag.x = e.clientX;
    drag.y = e.clientY;
    const cam = drag.pan ? pan(scene.camera, dx, dy, img.clientHeight) : orbit(scene.camera, dx, dy);
    scene = { ...scene, camera: cam };
    drag.moved = true;
    send(body(true));
  });
  const end = () => {
    if (!drag) return;
    const moved = drag.moved;
    drag = null;
    if (moved) commit();
  };
  img.addEventListener("pointerup", end);
  img.addEventListener("pointercancel", end);
  let wheelTimer = null;
  img.addEventListener(
    "wheel",
    (e) => {
      e.preventDefault();
      const px = e.deltaMode === 1 ? e.deltaY * 16 : e.deltaY;
      scene = { ...scene, camera: zoom(scene.camera, Math.exp(px * 0.0015)) };
      send(body(true));
      clearTimeout(wheelTimer);
      wheelTimer = setTimeout(commit, 250);
    },
    { passive: false },
  );

  function commit() {
    still();
    model.set("scene", scene);
    model.save_changes();
  }

  // the kernel changed the scene (an assignment, a preset): render it
  model.on("change:scene", () => {
    scene = model.get("scene");
    size();
    if (canon(scene) !== lastStill) still();
  });

  function fillPresets() {
    picker.replaceChildren(new Option("transfer function preset", ""));
    for (const [key, name] of model.get("presets")) picker.append(new Option(name, key));
    picker.value = model.get("preset");
  }
  fillPresets();
  model.on("change:presets", fillPresets);
  model.on("change:preset", () => (picker.value = model.get("preset")));
  picker.addEventListener("change", () => {
    model.set("preset", picker.value);
    model.save_changes();
  });

  still();
  return () => {
    if (objectUrl) URL.revokeObjectURL(objectUrl);
  };
}

export default { render };
