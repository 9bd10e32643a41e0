// api.js: the only module that talks HTTP. One function per endpoint of the public contract
// (docs/api.md, the OpenAPI document at /openapi.json); every failure becomes an ApiError carrying the server's `detail` text.
//
// A bearer token (for services started with VOXCAST_TOKEN) is taken from `?token=` once and kept in
// sessionStorage; it is sent on every request, including the slice and render images, which is why images
// are fetched as blobs rather than pointed at by <img src>.

const TOKEN_KEY = "voxcast.token";

export class ApiError extends Error {
  constructor(status, detail) {
    super(detail);
    this.status = status;
    this.detail = detail;
  }
}

export function isAbort(err) {
  return err?.name === "AbortError";
}

(function takeTokenFromUrl() {
  const params = new URLSearchParams(location.search);
  if (params.has("token")) sessionStorage.setItem(TOKEN_KEY, params.get("token"));
})();

export function setToken(token) {
  if (token) sessionStorage.setItem(TOKEN_KEY, token);
  else sessionStorage.removeItem(TOKEN_KEY);
}

function authHeaders() {
  const token = sessionStorage.getItem(TOKEN_KEY);
  return token ? { Authorization: `Bearer ${token}` } : {};
}

// FastAPI's own 422s put a list in `detail`; ours is a string. Either way give a person one line.
function detailText(body, status) {
  const d = body?.detail;
  if (typeof d === "string") return d;
  if (Array.isArray(d)) return d.map((e) => `${(e.loc || []).join(".")}: ${e.msg}`).join("; ");
  return `HTTP ${status}`;
}

async function errorOf(resp) {
  let body = null;
  try {
    body = await resp.json();
  } catch {
    /* not JSON: fall back to the status */
  }
  return new ApiError(resp.status, detailText(body, resp.status));
}

async function request(path, { method = "GET", json, signal } = {}) {
  const headers = { ...authHeaders() };
  let body;
  if (json !== undefined) {
    headers["Content-Type"] = "application/json";
    body = JSON.stringify(json);
  }
  const resp = await fetch(path, { method, headers, body, signal });
  if (!resp.ok) throw await errorOf(resp);
  return resp;
}

export async function listVolumes() {
  return (await request("/volumes")).json();
}

export async function getVolume(id) {
  return (await request(`/volumes/${encodeURIComponent(id)}`)).json();
}

export async function deleteVolume(id) {
  await request(`/volumes/${encodeURIComponent(id)}`, { method: "DELETE" });
}

export async function histogram(id, bins = 256, of = "value") {
  const q = of === "value" ? "" : `&of=${of}`;
  return (await request(`/volumes/${encodeURIComponent(id)}/histogram?bins=${bins}${q}`)).json();
}

function query(params) {
  const q = new URLSearchParams();
  for (const [k, v] of Object.entries(params)) if (v !== null && v !== undefined) q.set(k, String(v));
  return q;
}

/** One index-aligned slice as a PNG blob. params: {axis, index, window, level, threshold, frame} (nulls left out). */
export async function slice(id, params, signal) {
  return (await request(`/volumes/${encodeURIComponent(id)}/slice?${query(params)}`, { signal })).blob();
}

/** One anatomical (world-frame) slice as a PNG blob. params: {plane, position, pixel_size, convention,
 * interpolation, window, level, threshold, frame} (nulls left out). */
export async function reslice(id, params, signal) {
  return (await request(`/volumes/${encodeURIComponent(id)}/reslice?${query(params)}`, { signal })).blob();
}

/** Server-Timing's duration of the metric `name`, in ms, or null: "render;dur=12.3, estimate;dur=80" -> 80
 * for "estimate". */
export function timingDuration(header, name) {
  const m = new RegExp(`(?:^|,)\\s*${name}\\s*;[^,]*?dur=([\\d.]+)`).exec(header || "");
  return m ? parseFloat(m[1]) : null;
}

/** Server-Timing "render;dur=12.3" -> 12.3 (ms), or null. */
export function renderDuration(header) {
  return timingDuration(header, "render");
}

/** "X-Render-Size: 160x120" (the rays the service cast) -> [160, 120], or null. */
export function renderSize(header) {
  const m = /^\s*(\d+)x(\d+)\s*$/.exec(header || "");
  return m ? [Number(m[1]), Number(m[2])] : null;
}

/** "X-Error-Estimate: rmse=0.0012; max=0.034" (a Scene with estimate_error) -> {rmse, max}, or null.
 * The service writes Python floats, so "inf" and "nan" read as Infinity and NaN. */
export function errorEstimate(header) {
  const fields = {};
  for (const part of (header || "").split(";")) {
    const [k, v] = part.split("=").map((t) => t.trim());
    if (k && v !== undefined) fields[k] = Number(v.replace(/^([-+]?)inf$/i, "$1Infinity"));
  }
  return "rmse" in fields && "max" in fields ? { rmse: fields.rmse, max: fields.max } : null;
}

/**
 * POST a Scene; resolves to {blob, renderMs, sampleDistance, renderSize ([w, h] of the rays cast, or null),
 * errorEstimate ({rmse, max} when the Scene asked for estimate_error, else null), estimateMs (the time the
 * estimate's companion frame took, or null), bytes, format, width, height, wallMs}.
 * Rejects with ApiError, or an AbortError when `signal` fires.
 */
export async function render(id, scene, signal) {
  const t0 = performance.now();
  const resp = await request(`/volumes/${encodeURIComponent(id)}/render`, { method: "POST", json: scene, signal });
  const blob = await resp.blob();
  const sd = resp.headers.get("X-Sample-Distance");
  return {
    blob,
    renderMs: renderDuration(resp.headers.get("Server-Timing")),
    sampleDistance: sd === null ? null : parseFloat(sd),
    renderSize: renderSize(resp.headers.get("X-Render-Size")),
    errorEstimate: errorEstimate(resp.headers.get("X-Error-Estimate")),
    estimateMs: timingDuration(resp.headers.get("Server-Timing"), "estimate"),
    bytes: blob.size,
    format: scene.format,
    width: scene.width,
    height: scene.height,
    wallMs: performance.now() - t0,
  };
}

/**
 * Upload a volume with progress (XMLHttpRequest: fetch cannot report upload progress). `files`: one File,
 * or several (a DICOM series, a folder): each goes as its own `file` part of ONE request, named by its
 * file name. fields: extra text fields (name, spacing, ...); onProgress(fraction in [0, 1]).
 * Resolves to the new volume's metadata; rejects with ApiError carrying the server's detail.
 */
export function uploadVolume(files, fields = {}, onProgress = () => {}) {
  return new Promise((resolve, reject) => {
    const form = new FormData();
    for (const file of Array.isArray(files) ? files : [files]) form.append("file", file, file.name);
    for (const [k, v] of Object.entries(fields)) if (v !== "" && v != null) form.append(k, v);
    const xhr = new XMLHttpRequest();
    xhr.open("POST", "/volumes");
    for (const [k, v] of Object.entries(authHeaders())) xhr.setRequestHeader(k, v);
    xhr.responseType = "json";
    xhr.upload.onprogress = (e) => {
      if (e.lengthComputable) onProgress(e.loaded / e.total);
    };
    xhr.onload = () => {
      if (xhr.status >= 200 && xhr.status < 300) resolve(xhr.response);
      else reject(new ApiError(xhr.status, detailText(xhr.response, xhr.status)));
    };
    xhr.onerror = () => reject(new ApiError(0, "the upload failed: the service could not be reached"));
    xhr.send(form);
  });
}

/** What lies under image points [col, row] (pixel units) of a Scene: {picks: [{hit, world, distance, value, label}]}. */
export async function pick(id, scene, pixels) {
  return (await request(`/volumes/${encodeURIComponent(id)}/pick`, { method: "POST", json: { scene, pixels } })).json();
}
