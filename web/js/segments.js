// segments.js: the segments panel (Scene v2 `labels`): pick a label volume (one whose metadata says
// is_labels), then per segment a colour, an opacity and an eye. A segment whose eye is shut is sent with
// opacity 0: a mask, its points leave the rendered domain in every mode. Names and colours come from the
// label volume's metadata (a 3D Slicer .seg.nrrd names them); segments without a colour get one from a
// fixed palette. At most 256 segments are sent (the contract's limit), in the metadata's order.

const PALETTE = [[0.9, 0.3, 0.25], [0.3, 0.7, 0.35], [0.3, 0.5, 0.95], [0.95, 0.8, 0.25], [0.7, 0.35, 0.85],
  [0.25, 0.8, 0.8], [0.95, 0.55, 0.2], [0.6, 0.6, 0.6]];
const MAX_SEGMENTS = 256;
const hex = (rgb) => "#" + rgb.map((v) => Math.round(v * 255).toString(16).padStart(2, "0")).join("");
const rgb = (h) => [1, 3, 5].map((i) => parseInt(h.slice(i, i + 2), 16) / 255);

export class SegmentsPanel {
  /** hooks: {change()} */
  constructor(root, hooks) {
    this.hooks = hooks;
    this.volume = null; // the rendered volume's id (a label volume is not drawn over itself)
    this.labelVolume = null;
    this.segments = []; // {label, name, color, opacity, visible}
    root.innerHTML = `<h2>Segments</h2>
      <select data-testid="segments-volume" aria-label="label volume"></select>
      <ul class="segments" data-testid="segments"></ul>`;
    this.select = root.querySelector("select");
    this.list = root.querySelector("ul");
    this.select.addEventListener("change", () => this.pick(this.select.value));
  }

  /** The stored volumes (to list the label volumes) and the one rendered. */
  setVolumes(volumes, currentId) {
    this.volume = currentId;
    this.labelVolumes = volumes.filter((v) => v.is_labels && v.id !== currentId);
    const keep = this.labelVolume && this.labelVolumes.some((v) => v.id === this.labelVolume.id) ? this.labelVolume.id : "";
    this.select.replaceChildren(new Option("no segmentation", ""),
      ...this.labelVolumes.map((v) => new Option(`${v.name} (${(v.segments || []).length} segments)`, v.id)));
    this.select.value = keep;
    if (!keep) this.pick("");
  }

  pick(id) {
    this.labelVolume = this.labelVolumes?.find((v) => v.id === id) || null;
    const segs = (this.labelVolume?.segments || []).slice(0, MAX_SEGMENTS);
    this.segments = segs.map((s, i) => ({ label: s.label, name: s.name || `label ${s.label}`,
      color: s.color || PALETTE[i % PALETTE.length], opacity: 0.4, visible: true }));
    this.show();
    this.hooks.change();
  }

  show() {
    this.list.replaceChildren(...this.segments.map((s) => {
      const li = document.createElement("li");
      li.innerHTML = `<label class="eye" title="show / hide (hidden = masked out)"><input type="checkbox"
          data-testid="segment-${s.label}-visible" ${s.visible ? "checked" : ""}><span aria-hidden="true">👁</span></label>
        <input type="color" value="${hex(s.color)}" data-testid="segment-${s.label}-color" aria-label="colour">
        <input type="range" min="0" max="1" step="0.01" value="${s.opacity}" data-testid="segment-${s.label}-opacity" aria-label="opacity">
        <span class="segment-name"></span>`;
      li.querySelector(".segment-name").textContent = s.name;
      const [eye, colour, opacity] = li.querySelectorAll("input");
      eye.addEventListener("change", () => { s.visible = eye.checked; this.hooks.change(); });
      colour.addEventListener("input", () => { s.color = rgb(colour.value); this.hooks.change(); });
      opacity.addEventListener("input", () => { s.opacity = Number(opacity.value); this.hooks.change(); });
      return li;
    }));
  }

  /** A segment's name, for the pick read-out. */
  nameOf(label) {
    return this.segments.find((s) => s.label === label)?.name ?? null;
  }

  sceneFields() {
    if (!this.labelVolume || !this.segments.length) return {};
    return { labels: { volume_id: this.labelVolume.id, segments: this.segments.map((s) => (
      { label: s.label, color: [...s.color], opacity: s.visible ? s.opacity : 0 })) } };
  }
}
