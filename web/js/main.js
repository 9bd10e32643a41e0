// main.js: wires the page together: volume list and upload (files, folders), metadata, presets, TF file
// I/O, time points of 4-D volumes, window presets, the view's persistence (reload, save/load file), help
// and the actions (reset, save PNG, copy scene). Each widget lives in its own module; this one only
// connects them.
//
// URL parameters: ?volume=<id> opens that volume; ?max=<px> caps the rendered frame's longer side
// (default 640; the browser tests use 256); ?token=<t> sets the bearer token (see api.js). The last view
// (state.js) is kept in localStorage and restored when the same volume opens again.

import * as api from "./api.js";
import { Controls } from "./controls.js";
import { buildPreset, loadPresets, looksLikeCT, parseTF, WINDOW_PRESETS, windowFor } from "./presets.js";
import { SliceViews } from "./slices.js";
import { applyView, captureView, parseView, STORAGE_KEY } from "./state.js";
import { TFEditor } from "./tf-editor.js";
import { Viewer } from "./viewer.js";
import { ClipControls } from "./clip.js";
import { GradientOpacity } from "./gradient-opacity.js";
import { Picker } from "./pick.js";
import { SegmentsPanel } from "./segments.js";
import { LightControls } from "./light.js";

const $ = (id) => document.getElementById(id);
const params = new URLSearchParams(location.search);

let volumes = [];
let current = null;
let presets = [];
let frame = 0; // the time point shown (4-D volumes)

const viewer = new Viewer(
  { container: $("viewport"), frame: $("frame"), overlay: $("overlay"), renderTime: $("render-time"),
    errorEstimate: $("error-estimate"), frameInfo: $("frame-info"), message: $("view-message") },
  {
    maxSize: Number(params.get("max")) || 640,
    sceneOptions: () => ({ ...controls.sceneFields(), ...clip.sceneFields(), ...segments.sceneFields(),
      ...gradientOpacity.sceneFields(), ...light.sceneFields(), transfer_function: tf.getTF(),
      ...(current?.frames > 1 ? { frame } : {}) }),
    onFrame: () => persist(),
  },
);

const tf = new TFEditor(
  { root: $("tf-editor"), canvas: $("tf-canvas"), svg: $("tf-svg"), bar: $("tf-bar"), stops: $("tf-stops"), picker: $("tf-picker"),
    readout: $("tf-readout"),
    edit: { box: $("tf-point-edit"), value: $("tf-point-value"), opacity: $("tf-point-opacity"), colour: $("tf-point-colour") } },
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
  onPlanes: (planes) => {
    viewer.setPlanes(planes);
    if (clip.planesMoved()) viewer.changed(); // clip planes move with their slices
    persist();
  },
  onError: (text) => setStatus(text, true),
});
// v2 domain and material controls (each its own module; they add Scene fields, the viewer renders)
const clip = new ClipControls($("clip-card"), {
  change: () => viewer.changed(),
  camera: () => viewer.camera.toContract(),
  frame: () => viewer.frameSize(),
  slicePoint: () => { const w = slices.world(); return [w.x, w.y, w.z]; },
});
const segments = new SegmentsPanel($("segments-card"), { change: () => viewer.changed() });
const gradientOpacity = new GradientOpacity($("gradient-opacity"), { change: () => viewer.changed() });
const light = new LightControls($("light-card"), {
  change: () => viewer.changed(),
  shaded: () => controls.sceneFields().shading != null,
});
new Picker($("viewport"), $("pick-readout"), {
  scene: () => viewer.scene("still"),
  volumeId: () => current?.id,
  moveTo: (p) => slices.setWorld(p),
  segmentName: (label) => segments.nameOf(label),
});

slices.onWindowLevel = (wl) => {
  $("window-preset").value = "";
  showWindowLevel(wl);
};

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

/** Fill the volume list and open `selectId` (or the first); `saved` (a view) is restored if it is that volume's. */
async function refreshVolumes(selectId, saved = null) {
  volumes = await api.listVolumes();
  if (current) segments.setVolumes(volumes, current.id); // a new label volume is offered at once
  const sel = $("volume-select");
  sel.replaceChildren(...volumes.map((v) => new Option(`${v.name} (${v.dims.join("×")})`, v.id)));
  if (!volumes.length) {
    sel.append(new Option("no volumes: upload one", ""));
    return;
  }
  const id = volumes.some((v) => v.id === selectId) ? selectId : volumes[0].id;
  sel.value = id;
  if (id !== current?.id) await selectVolume(id, saved?.volumeId === id ? saved : null);
}

/** Open a volume; `view` (state.js) restores a saved view over the volume's defaults. */
async function selectVolume(id, view = null) {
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
  clip.setVolume(meta);
  segments.setVolumes(volumes, meta.id);
  gradientOpacity.setVolume(meta);
  $("window-preset").value = "";
  showWindowLevel(slices.wl);
  showFrames(meta);
  viewer.setVolume(meta);
  if (view) restore(view);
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

/** Upload one volume: a single file, or every file of a series / folder as parts of one request. */
async function upload(files, folder = null) {
  files = [...(files || [])].filter((f) => !f.name.startsWith(".")); // .DS_Store and the like
  if (!files.length) return;
  const what = files.length === 1 ? files[0].name : `${folder || "series"} (${files.length} files)`;
  const size = files.reduce((n, f) => n + f.size, 0);
  const bar = $("upload-progress");
  bar.hidden = false;
  bar.firstElementChild.style.width = "0%";
  setStatus(`uploading ${what} (${fmtBytes(size)})…`);
  const fields = { name: $("up-name").value.trim() || folder || "", spacing: $("up-spacing").value.trim(),
    origin: $("up-origin").value.trim() };
  try {
    const meta = await api.uploadVolume(files, fields, (f) => {
      bar.firstElementChild.style.width = `${(100 * f).toFixed(1)}%`;
      if (f >= 1) setStatus(`${what}: sent, the service is reading it…`);
    });
    const frames = meta.frames > 1 ? `, ${meta.frames} time points` : "";
    const parts = files.length > 1 ? ` from ${files.length} files` : "";
    setStatus(`added ${meta.name}: ${meta.dims.join(" × ")} ${meta.dtype}${frames}${parts}`);
    await refreshVolumes(meta.id);
  } catch (err) {
    setStatus(`${what} refused: ${err.detail || err.message}`, true);
  } finally {
    bar.hidden = true;
    $("upload").value = "";
    $("upload-folder").value = "";
  }
}

/** The folder a picked file came from (webkitdirectory gives "folder/sub/file"). */
const folderOf = (files) => files[0]?.webkitRelativePath?.split("/")[0] || null;

/** The files of a drop, walking dropped folders (the entries API: a DataTransfer lists only top-level
 * files); {files, folder}. The entries must be taken before the first await: the drop's items expire. */
async function filesOfDrop(dt) {
  const entries = [...(dt?.items || [])].map((item) => item.webkitGetAsEntry?.()).filter(Boolean);
  if (!entries.some((e) => e.isDirectory)) return { files: [...(dt?.files || [])], folder: null };
  const files = [];
  const walk = async (entry) => {
    if (entry.isFile) {
      files.push(await new Promise((resolve, reject) => entry.file(resolve, reject)));
    } else if (entry.isDirectory) {
      const reader = entry.createReader();
      for (;;) { // readEntries answers in batches until it answers none
        const batch = await new Promise((resolve, reject) => reader.readEntries(resolve, reject));
        if (!batch.length) break;
        for (const e of batch) await walk(e);
      }
    }
  };
  for (const e of entries) await walk(e);
  return { files, folder: entries.find((e) => e.isDirectory).name };
}

$("upload").addEventListener("change", (e) => upload(e.target.files));
$("upload-folder").addEventListener("change", (e) => upload(e.target.files, folderOf([...e.target.files])));
const zone = $("dropzone");
for (const ev of ["dragenter", "dragover"]) {
  document.addEventListener(ev, (e) => {
    e.preventDefault();
    zone.classList.add("hover");
  });
}
for (const ev of ["dragleave", "drop"]) document.addEventListener(ev, () => zone.classList.remove("hover"));
document.addEventListener("drop", async (e) => {
  e.preventDefault();
  const { files, folder } = await filesOfDrop(e.dataTransfer);
  upload(files, folder);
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
  for (const [id, v] of [["wl-window", wl.window], ["wl-level", wl.level]]) {
    if (document.activeElement !== $(id)) $(id).value = String(num(v));
  }
  persist();
}

function setWindowLevel(window, level) {
  slices.setWindowLevel(window, level);
  showWindowLevel(slices.wl);
}

$("window-preset").append(...WINDOW_PRESETS.map((p) => new Option(p.label, p.name)));
$("window-preset").addEventListener("change", (e) => {
  if (!current) return;
  if (e.target.value === "full") return setWindowLevel(slices.defaultWL.window, slices.defaultWL.level);
  const preset = WINDOW_PRESETS.find((p) => p.name === e.target.value);
  if (preset) {
    const wl = windowFor(preset, current);
    setWindowLevel(wl.window, wl.level);
  }
});
for (const id of ["wl-window", "wl-level"]) {
  $(id).addEventListener("change", () => {
    const w = Number($("wl-window").value);
    const l = Number($("wl-level").value);
    $("window-preset").value = "";
    if (w > 0 && Number.isFinite(l) && $("wl-level").value !== "") setWindowLevel(w, l);
    else showWindowLevel(slices.wl); // refused: show what is in force
  });
}
$("slice-convention").addEventListener("change", (e) => {
  slices.setConvention(e.target.value);
  persist();
});

function showThreshold() {
  const on = $("threshold-on").checked;
  $("threshold-out").textContent = num($("threshold").value);
  $("threshold").disabled = !on;
  slices.setThreshold(on ? Number($("threshold").value) : null);
  persist();
}
$("threshold-on").addEventListener("input", showThreshold);
$("threshold").addEventListener("input", showThreshold);

// ---------------------------------------------------------------- time points (4-D)
let playTimer = null;

function showFrames(meta) {
  pause();
  frame = 0;
  const n = meta.frames || 1;
  $("frame-bar").hidden = n <= 1;
  $("frame-slider").max = String(n - 1);
  showFrame();
}

function showFrame() {
  $("frame-slider").value = String(frame);
  const dt = current?.frame_interval_s;
  $("frame-out").textContent = `${frame + 1} / ${current?.frames || 1}` + (dt ? ` · ${num(frame * dt)} s` : "");
}

function setFrame(n) {
  if (!current || !(current.frames > 1)) return;
  frame = ((Math.round(n) % current.frames) + current.frames) % current.frames;
  showFrame();
  slices.setFrame(frame);
  viewer.changed();
}

function play() {
  if (!current || !(current.frames > 1) || playTimer) return;
  // Interactive frames while playing: the scheduler drops time points the renderer cannot keep up with.
  const period = Math.max(150, Math.min(2000, 1000 * (current.frame_interval_s || 0.4)));
  viewer.beginInteraction();
  playTimer = setInterval(() => setFrame(frame + 1), period);
  $("frame-play").textContent = "❚❚";
  $("frame-play").setAttribute("aria-label", "pause");
  $("frame-play").dataset.playing = "true";
}

function pause() {
  if (!playTimer) return;
  clearInterval(playTimer);
  playTimer = null;
  viewer.endInteraction();
  $("frame-play").textContent = "▶";
  $("frame-play").setAttribute("aria-label", "play");
  delete $("frame-play").dataset.playing;
}

$("frame-play").addEventListener("click", () => (playTimer ? pause() : play()));
$("frame-slider").addEventListener("input", (e) => {
  pause();
  setFrame(Number(e.target.value));
});

// ---------------------------------------------------------------- the view: reload, save, load
let persistTimer = null;

/** Keep the view in localStorage (debounced): a reload restores it. */
function persist() {
  clearTimeout(persistTimer);
  persistTimer = setTimeout(() => {
    if (!current) return;
    try {
      localStorage.setItem(STORAGE_KEY, JSON.stringify(captureView({ volume: current, viewer, slices })));
    } catch {
      /* storage full or disabled: the view just does not survive a reload */
    }
  }, 300);
}

function storedView() {
  try {
    return parseView(localStorage.getItem(STORAGE_KEY) || "null");
  } catch {
    return null;
  }
}

/** Apply a parsed view to the loaded volume. */
function restore(view) {
  const t = view.slices?.threshold;
  $("threshold-on").checked = Number.isFinite(t);
  if (Number.isFinite(t)) $("threshold").value = String(t);
  showThreshold();
  if (view.slices?.convention) $("slice-convention").value = view.slices.convention;
  $("preset").value = "";
  // The crop box has its control (clip.js): it takes the crop, so "Reset crop" undoes it. The fields no
  // control can show as they are (free clip planes, light, labels, gradient opacity) are carried through.
  const { crop, ...scene } = view.scene;
  if (crop) clip.setCrop(crop);
  applyView({ viewer, tf, controls, slices, setFrame }, { ...view, scene });
  showWindowLevel(slices.wl);
}

$("scene-save").addEventListener("click", () => {
  if (!current) return;
  const text = JSON.stringify(captureView({ volume: current, viewer, slices }), null, 2);
  download(new Blob([text], { type: "application/json" }), `${baseName()}-view.json`);
});
$("scene-load").addEventListener("change", async (e) => {
  const file = e.target.files[0];
  e.target.value = "";
  if (!file) return;
  try {
    const view = parseView(await file.text());
    const vol = volumes.find((v) => v.id === view.volumeId) || volumes.find((v) => v.name === view.volumeName);
    if (!vol && !current) throw new Error("its volume is not on this service, and none is open");
    if (vol && vol.id !== current?.id) {
      $("volume-select").value = vol.id;
      await selectVolume(vol.id, view);
    } else {
      restore(view);
    }
    setStatus(vol ? `view restored from ${file.name}` : `view from ${file.name} applied to ${current.name} (its volume is not here)`);
  } catch (err) {
    setStatus(`${file.name}: not a saved view (${err.message})`, true);
  }
});

// ---------------------------------------------------------------- help
function showHelp(on) {
  $("help-overlay").hidden = !on;
  if (on) $("help-close").focus();
}
$("help").addEventListener("click", () => showHelp($("help-overlay").hidden));
$("help-close").addEventListener("click", () => showHelp(false));
$("help-overlay").addEventListener("click", (e) => e.target === $("help-overlay") && showHelp(false));
document.addEventListener("keydown", (e) => {
  if (e.key === "Escape" && !$("help-overlay").hidden) return showHelp(false);
  if (e.target.closest?.("input, select, textarea") || e.ctrlKey || e.metaKey || e.altKey) return;
  if (e.key === "?") {
    showHelp($("help-overlay").hidden);
    e.preventDefault();
  } else if (e.key === " " && current?.frames > 1 && !e.target.closest?.("button")) {
    playTimer ? pause() : play();
    e.preventDefault();
  }
});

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
    const saved = storedView();
    const wanted = params.get("volume") || saved?.volumeId;
    await refreshVolumes(wanted, saved);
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
window.voxcast = { viewer, tf, slices, controls, get volume() { return current; }, get frame() { return frame; } };
start();
