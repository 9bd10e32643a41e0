// light.js: the directional light (Scene v2 `light`) and its shadows toggle. Azimuth and elevation are
// world angles of where the light comes FROM (azimuth from +x towards +y, elevation above the x-y plane), so
// the Scene's `direction` (where it travels) is their negation. Off, the field is left out and the frame is
// the headlight's (the same bytes). Shadows need shading (the service answers 422 without it), so they are
// only sent with a shaded scene.

export class LightControls {
  /** hooks: {change(), shaded() -> bool} */
  constructor(root, hooks) {
    this.hooks = hooks;
    root.innerHTML = `<label class="check"><input type="checkbox" data-testid="light-on"> Directional light
        <span class="dim">(instead of the headlight)</span></label>
      <label>azimuth <output></output><input type="range" min="-180" max="180" step="1" value="45" data-testid="light-azimuth"></label>
      <label>elevation <output></output><input type="range" min="-90" max="90" step="1" value="45" data-testid="light-elevation"></label>
      <label class="check"><input type="checkbox" data-testid="shadows"> Shadows <span class="dim">(shaded composite and isosurface)</span></label>`;
    this.on = root.querySelector("[data-testid=light-on]");
    this.azimuth = root.querySelector("[data-testid=light-azimuth]");
    this.elevation = root.querySelector("[data-testid=light-elevation]");
    this.shadows = root.querySelector("[data-testid=shadows]");
    this.outs = root.querySelectorAll("output");
    for (const r of [this.azimuth, this.elevation]) {
      r.addEventListener("input", () => {
        this.show();
        if (this.on.checked) this.hooks.change();
      });
    }
    this.on.addEventListener("change", () => this.hooks.change());
    this.shadows.addEventListener("change", () => {
      if (this.shadows.checked) this.on.checked = true; // shadows are the light's
      this.hooks.change();
    });
    this.show();
  }

  show() {
    this.outs[0].textContent = `${this.azimuth.value}°`;
    this.outs[1].textContent = `${this.elevation.value}°`;
  }

  /** The Scene field: {light: {direction, shadows}} when on, else nothing. */
  sceneFields() {
    if (!this.on.checked) return {};
    const az = (Number(this.azimuth.value) * Math.PI) / 180;
    const el = (Number(this.elevation.value) * Math.PI) / 180;
    const towards = [Math.cos(el) * Math.cos(az), Math.cos(el) * Math.sin(az), Math.sin(el)];
    const direction = towards.map((c) => -Math.round(c * 1e6) / 1e6);
    return { light: { direction, shadows: this.shadows.checked && this.hooks.shaded() } };
  }
}
