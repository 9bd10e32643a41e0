// pick.js: click on the 3D view -> what is there (POST /volumes/{id}/pick on the frame's own Scene): a
// marker at the click, the world point (RAS, mm), the value and the segment under it in the read-out, and
// the slice views moved to that point. A press that moves more than a few pixels is an orbit, not a click.

import * as api from "./api.js";

const CLICK_SLOP_PX = 4;
const num = (x) => +Number(x).toPrecision(5);

export class Picker {
  /** hooks: {scene() -> the current still Scene, volumeId(), moveTo([x, y, z]), segmentName(label)} */
  constructor(viewport, readout, hooks) {
    this.hooks = hooks;
    this.readout = readout;
    this.marker = document.createElement("div");
    this.marker.className = "pick-marker";
    this.marker.hidden = true;
    viewport.append(this.marker);
    let down = null;
    viewport.addEventListener("pointerdown", (e) => { down = e.button === 0 ? [e.clientX, e.clientY] : null; });
    viewport.addEventListener("pointerup", (e) => {
      if (down && Math.hypot(e.clientX - down[0], e.clientY - down[1]) <= CLICK_SLOP_PX && !e.shiftKey) {
        this.pick(viewport, e);
      }
      down = null;
    });
  }

  async pick(viewport, e) {
    const id = this.hooks.volumeId();
    if (!id) return;
    const rect = viewport.getBoundingClientRect();
    const scene = this.hooks.scene();
    const col = ((e.clientX - rect.left) / rect.width) * scene.width;
    const row = ((e.clientY - rect.top) / rect.height) * scene.height;
    this.marker.style.left = `${e.clientX - rect.left}px`;
    this.marker.style.top = `${e.clientY - rect.top}px`;
    this.marker.hidden = false;
    try {
      const { picks: [p] } = await api.pick(id, scene, [[col, row]]);
      if (!p.hit) {
        this.readout.textContent = "nothing there";
        return;
      }
      let text = `${p.world.map((x) => x.toFixed(1)).join(", ")} mm · value ${num(p.value)}`;
      if (p.label !== null) {
        const name = this.hooks.segmentName(p.label);
        text += ` · label ${p.label}${name ? ` (${name})` : ""}`;
      }
      this.readout.textContent = text;
      this.hooks.moveTo(p.world);
    } catch (err) {
      this.readout.textContent = err.detail || err.message;
    }
  }
}
