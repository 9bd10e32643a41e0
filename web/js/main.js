// main.js: wires the page together: volume list and upload, metadata, presets, TF file I/O and the
// actions (reset, save PNG, copy scene). Each widget lives in its own module; this one only connects them.
//
// URL parameters: ?volume=<id> opens that volume; ?max=<px> caps the rendered frame's longer side
// (default 640; the browser tests use 256); ?token=<t> sets the bearer token (see api.js).

import * as api from "./api.js";
import { Controls } from "./controls.js";
import { buildPreset, loadPresets, parseTF } from "./presets.js";
import { SliceViews } from "./slices.js";
import { TFEditor } from "./tf-editor.js";
import { Viewer } from "./viewer.js";

const $ = (id) => document.getElementById(id);
const params = new URLSearchParams(location.search);

let volumes = [];
let current = null;
let presets = [];

const viewer = new Viewer(
  { container: $("viewport"), frame: $("frame"), overlay: $("overlay"), renderTime: $("render-time"),
    frameInfo: $("frame-info"), message: $("view-message") },
  {
    maxSize: Number(params.get("max")) || 640,
    sceneOptions: () => ({ ...controls.sceneFields(), transfer_function: tf.getTF() }),
  },
);

const tf = new TFEditor(
  { root: $("tf-editor"), canvas: $("tf-canvas"), svg: $("tf-svg"), bar: $("tf-bar"), stops: $("tf-stops"), picker: $("tf-picker"),
    readout: $("tf-readout") },
  {
    begin: () => viewer.beginInteraction(),
    change: () => {
      $("preset").value = "";
      viewer.changed();
    },
    end: () => viewer.endInteraction(),
  },
);

const controls = new Controls({
  change: () => viewer.changed(),
  projection: (p, fov) => viewer.setProjection(p, fov),
});

const slices = new SliceViews($("slices"), {
  onPlanes: (planes) => viewer.setPlanes(planes),
  onError: (text) => setStatus(text, true),
});
slices.onWindowLevel = showWindowLevel;

// ---------------------------------------------------------------- volumes
function fmtBytes(n) {
  const units = ["B", "KiB", "MiB", "GiB"];
  let u = 0;
  while (n >= 1024 && u < units.length - 1) {
    n /= 1024;
    u += 1;
  }
  return `${n.toFixed(u ? 1 : 0)} ${units[u]}`;
}

const num = (x) => +Number(x).toPrecision(5);

function showMeta(m) {
  const dims = m.dims.join(" × ");
  const sp = m.spacing.map(num).join(" × ");
  $("meta").innerHTML = `<span>${dims}</span><span>${m.dtype}</span><span>${sp} mm</span>`
    + `<span>range ${num(m.range[0])} … ${num(m.range[1])}</span><span>${fmtBytes(m.bytes)}</span>`;
  $("meta").title = `id ${m.id}\norigin ${m.origin.map(num).join(", ")} mm\ndirection (rows) ${JSON.stringify(m.direction)}`;
  $("tf-lo").textContent = num(m.range[0]);
  $("tf-hi").textContent = num(m.range[1]);
}

async function refreshVolumes(selectId) {
  volumes = await api.listVolumes();
  const sel = $("volume-select");
  sel.replaceChildren(...volumes.map((v) => new Option(`${v.name} (${v.dims.join("×")})`, v.id)));
  if (!volumes.length) {
    sel.append(new Option("no volumes: upload one", ""));
    return;
  }
  const id = volumes.some((v) => v.id === selectId) ? selectId : volumes[0].id;
  sel.value = id;
  if (id !== current?.id) await selectVolume(id);
}

const looksLikeCT = (m) => m.range[0] <= -500 && m.range[1] >= 500;

async function selectVolume(id) {
  const meta = volumes.find((v) => v.id === id) || (await api.getVolume(id));
  current = meta;
  showMeta(meta);
  controls.setVolume(meta);
  const hist = await api.histogram(id, 256).catch(() => null);
  if (current !== meta) return; // another volume was picked meanwhile
  tf.setVolume(meta.range, hist);
  const threshold = $("threshold");
  threshold.min = String(meta.range[0]);
  threshold.max = String(meta.range[1]);
  threshold.value = String(meta.range[0] + 0.6 * (meta.range[1] - meta.range[0]));
  showThreshold();
  const preferred = looksLikeCT(meta) ? "CT soft tissue" : "MR default";
  const preset = presets.find((p) => p.name === preferred);
  if (preset) applyPreset(preset, false);
  slices.setVolume(meta);
  showWindowLevel(slices.wl);
  viewer.setVolume(meta);
  history.replaceState(null, "", `?${new URLSearchParams({ ...Object.fromEntries(params), volume: id })}`);
}

$("volume-select").addEventListener("change", (e) => e.target.value && selectVolume(e.target.value));

$("delete-volume").addEventListener("click", async () => {
  if (!current || !confirm(`Delete "${current.name}" from the service?`)) return;
  try {
    await api.deleteVolume(current.id);
    current = null;
    await refreshVolumes();
  } catch (err) {
    setStatus(err.detail || err.message, true);
  }
});

// ---------------------------------------------------------------- upload
function setStatus(text, isError = false) {
  const el = $("upload-status");
  el.textContent = text;
  el.classList.toggle("error", isError);
}

async function upload(file) {
  if (!file) return;
  const bar = $("upload-progress");
  bar.hidden = false;
  bar.firstElementChild.style.width = "0%";
  setStatus(`uploading ${file.name} (${fmtBytes(file.size)})…`);
  const fields = { name: $("up-name").value.trim(), spacing: $("up-spacing").value.trim(), origin: $("up-origin").value.trim() };
  try {
    const meta = await api.uploadVolume(file, fields, (f) => {
      bar.firstElementChild.style.width = `${(100 * f).toFixed(1)}%`;
      if (f >= 1) setStatus(`${file.name}: sent, the service is reading it…`);
    });
    setStatus(`added ${meta.name}: ${meta.dims.join(" × ")} ${meta.dtype}`);
    await refreshVolumes(meta.id);
  } catch (err) {
    setStatus(`${file.name} refused: ${err.detail || err.message}`, true);
  } finally {
    bar.hidden = true;
    $("upload").value = "";
  }
}

$("upload").addEventListener("change", (e) => upload(e.target.files[0]));
const zone = $("dropzone");
for (const ev of ["dragenter", "dragover"]) {
  document.addEventListener(ev, (e) => {
    e.preventDefault();
    zone.classList.add("hover");
  });
}
for (const ev of ["dragleave", "drop"]) document.addEventListener(ev, () => zone.classList.remove("hover"));
document.addEventListener("drop", (e) => {
  e.preventDefault();
  upload(e.dataTransfer?.files?.[0]);
});

// ---------------------------------------------------------------- transfer function
function applyPreset(preset, render = true) {
  if (!current) return;
  const built = buildPreset(preset, current);
  tf.setTF(built.tf);
  if (built.mode) controls.setMode(built.mode);
  if (built.shading !== null) controls.setShading(built.shading);
  $("preset").value = preset.file;
  if (render) viewer.changed();
}

$("preset").addEventListener("change", (e) => {
  const p = presets.find((x) => x.file === e.target.value);
  if (p) applyPreset(p);
});
$("hist-log").addEventListener("input", (e) => tf.setLog(e.target.checked));

function download(blob, name) {
  const a = document.createElement("a");
  a.href = URL.createObjectURL(blob);
  a.download = name;
  a.click();
  setTimeout(() => URL.revokeObjectURL(a.href), 5000);
}

const baseName = () => (current?.name || "voxcast").replace(/[^\w.-]+/g, "_").replace(/^_+|_+$/g, "");

$("tf-save").addEventListener("click", () => {
  download(new Blob([JSON.stringify(tf.getTF(), null, 2)], { type: "application/json" }), `${baseName()}-tf.json`);
});
$("tf-load").addEventListener("change", async (e) => {
  const file = e.target.files[0];
  if (!file) return;
  try {
    tf.setTF(parseTF(await file.text()));
    $("preset").value = "";
    viewer.changed();
  } catch (err) {
    setStatus(`${file.name}: not a transfer function (${err.message})`, true);
  }
  e.target.value = "";
});

// ---------------------------------------------------------------- slices
function showWindowLevel(wl) {
  $("wl-readout").textContent = `W ${num(wl.window)} · L ${num(wl.level)}`;
}

function showThreshold() {
  const on = $("threshold-on").checked;
  $("threshold-out").textContent = num($("threshold").value);
  $("threshold").disabled = !on;
  slices.setThreshold(on ? Number($("threshold").value) : null);
}
$("threshold-on").addEventListener("input", showThreshold);
$("threshold").addEventListener("input", showThreshold);

// ---------------------------------------------------------------- actions
$("reset-camera").addEventListener("click", () => viewer.resetCamera());
// Keyboard: R resets, arrows orbit, +/- zoom (each key press is one interaction step).
const KEY_ORBIT = { ArrowLeft: [-20, 0], ArrowRight: [20, 0], ArrowUp: [0, -20], ArrowDown: [0, 20] };
$("viewport").addEventListener("keydown", (e) => {
  const cam = viewer.camera;
  if (e.key === "r" || e.key === "R") return viewer.resetCamera();
  if (KEY_ORBIT[e.key]) cam.orbit(...KEY_ORBIT[e.key]);
  else if (e.key === "+" || e.key === "=") cam.zoom(0.9);
  else if (e.key === "-") cam.zoom(1 / 0.9);
  else return;
  e.preventDefault();
  viewer.changed();
});
$("show-planes").addEventListener("input", (e) => {
  viewer.showPlanes = e.target.checked;
  viewer.drawOverlay();
});

$("save-png").addEventListener("click", async () => {
  if (!current) return;
  try {
    download(await viewer.pngBlob(), `${baseName()}.png`);
  } catch (err) {
    setStatus(`save failed: ${err.detail || err.message}`, true);
  }
});

$("copy-scene").addEventListener("click", async () => {
  if (!current) return;
  const text = JSON.stringify(viewer.sceneRequest(), null, 2);
  try {
    await navigator.clipboard.writeText(text);
  } catch {
    // No clipboard permission (an insecure origin, or a test browser): the old way.
    const area = Object.assign(document.createElement("textarea"), { value: text });
    document.body.append(area);
    area.select();
    document.execCommand("copy");
    area.remove();
  }
  window.lastCopiedScene = text;
  flash($("copy-scene"), "Copied");
});

function flash(button, text) {
  const old = button.textContent;
  button.textContent = text;
  setTimeout(() => (button.textContent = old), 1200);
}

// ---------------------------------------------------------------- start
async function start() {
  try {
    presets = await loadPresets();
    $("preset").append(...presets.map((p) => Object.assign(new Option(p.name, p.file), { title: p.description })));
  } catch (err) {
    console.warn("presets unavailable", err);
  }
  try {
    await refreshVolumes(params.get("volume"));
  } catch (err) {
    if (err.status === 401) {
      const token = prompt("This voxcast service needs an access token:");
      if (token) {
        api.setToken(token);
        location.reload();
      }
    }
    viewer.message(`cannot list volumes: ${err.detail || err.message}`);
  }
}

// For the console and the browser tests: the live objects.
window.voxcast = { viewer, tf, slices, controls, get volume() { return current; } };
start();
