// state.js: the whole view as one JSON object, so it survives a reload (localStorage) and can be saved to
// and loaded from a file.
//
// The object ("voxcast view", version 1):
//   {voxcast_view: 1, volume: {id, name}, scene: <the still frame's Scene, POSTable as it is>,
//    slices: {convention, crosshair: [x, y, z] (world mm), window, level, threshold}}
// `scene` carries the camera, transfer function, mode and every render control, the crop box, clip planes,
// segments, gradient opacity and light (those no control can show are carried through: controls.js),
// `estimate_error` (whether stills ask for the error estimate) and `frame` for 4-D volumes. A copied render
// request ({method, path, volume, scene}) or a bare Scene loads too: whatever fields it has are applied.

export const STORAGE_KEY = "voxcast.view";

/** The view object of the page's live widgets. */
export function captureView({ volume, viewer, slices }) {
  const w = slices.world();
  return {
    voxcast_view: 1,
    volume: { id: volume.id, name: volume.name },
    // estimate_error written out either way, so loading the file sets the control as it was saved
    scene: { estimate_error: false, ...viewer.scene("still") },
    slices: { convention: slices.convention, crosshair: [w.x, w.y, w.z], window: slices.wl.window,
      level: slices.wl.level, threshold: slices.threshold },
  };
}

/** Read a view from JSON text: {volumeId, volumeName, scene, slices}; throws an Error naming what is wrong. */
export function parseView(text) {
  const obj = JSON.parse(text);
  if (!obj || typeof obj !== "object") throw new Error("not a JSON object");
  const scene = obj.scene ?? (obj.camera && obj.transfer_function ? obj : null);
  if (!scene || typeof scene !== "object") throw new Error("no scene in it (a saved view, a copied scene or a Scene)");
  if (!scene.camera?.position || !scene.camera?.target) throw new Error("the scene has no camera position and target");
  const fromPath = /\/volumes\/([^/]+)\/render$/.exec(obj.path || "")?.[1];
  return {
    volumeId: obj.volume?.id ?? (fromPath ? decodeURIComponent(fromPath) : null),
    volumeName: obj.volume?.name ?? (typeof obj.volume === "string" ? obj.volume : null),
    scene,
    slices: obj.slices ?? null,
  };
}

/** Apply a parsed view to the widgets of the loaded volume (the caller selected it first). */
export function applyView({ viewer, tf, controls, slices, setFrame }, view) {
  const { scene } = view;
  viewer.camera.setContract(scene.camera);
  controls.apply({ ...scene, projection: scene.camera.projection, fov_deg: scene.camera.fov_deg });
  if (scene.transfer_function) tf.setTF({ unit_distance: 1, ...scene.transfer_function });
  if (Number.isInteger(scene.frame)) setFrame(scene.frame);
  const s = view.slices;
  if (s) {
    if (s.convention) slices.setConvention(s.convention);
    if (Array.isArray(s.crosshair)) slices.setWorld(s.crosshair);
    if (s.window > 0 && Number.isFinite(s.level)) slices.setWindowLevel(s.window, s.level);
  }
  viewer.changed();
}
