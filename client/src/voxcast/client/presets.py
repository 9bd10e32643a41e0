"""Transfer-function presets by name, as the service's web page offers them (`/presets/*.json`).

A preset file holds control points in `units`: "relative" (fractions of the volume's value range) or
"hu" (Hounsfield units, used as they are on CT-like data, whose range reaches below -500 and above 500,
else mapped from `reference_range` onto the volume's range), and `unit_distance_voxels`, the TF's unit
distance in voxels of the smallest spacing. `Preset.build(volume)` makes the contract's transfer function
for one volume, the same way the page's `web/js/presets.js` does, so a preset looks the same in both.
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict

from voxcast.client.scene import Mode, Shading, TransferFunction
from voxcast.client.volume import Volume


class Preset(BaseModel):
    model_config = ConfigDict(extra="ignore", frozen=True)

    file: str
    name: str
    description: str = ""
    units: Literal["relative", "hu"]
    reference_range: tuple[float, float] = (-1024.0, 3071.0)
    unit_distance_voxels: float = 1.0
    mode: Mode | None = None
    shading: bool | None = None
    color: list[tuple[float, float, float, float]]
    opacity: list[tuple[float, float]]

    @property
    def key(self) -> str:
        """The file name without `.json`: the name scripts use (`"ct-bone"`)."""
        return self.file.removesuffix(".json")

    def matches(self, name: str) -> bool:
        return name.lower() in (self.key.lower(), self.name.lower(), self.file.lower())

    def build(self, volume: Volume) -> tuple[TransferFunction, Mode | None, Shading | None]:
        """The transfer function for `volume`, with the preset's suggested mode and shading."""
        lo, hi = volume.range
        hi = hi if hi > lo else lo + 1
        if self.units == "relative":

            def value(t: float) -> float:
                return lo + t * (hi - lo)
        elif lo <= -500 and hi >= 500:  # CT in Hounsfield units: the preset's values as they are

            def value(t: float) -> float:
                return t
        else:
            r0, r1 = self.reference_range

            def value(t: float) -> float:
                return lo + (t - r0) / (r1 - r0) * (hi - lo)

        tf = TransferFunction(
            color=[(value(v), r, g, b) for v, r, g, b in self.color],
            opacity=[(value(v), a) for v, a in self.opacity],
            unit_distance=self.unit_distance_voxels * min(volume.spacing),
        )
        shading = None if self.shading is None else (Shading() if self.shading else None)
        return tf, self.mode, shading


def find(presets: list[Preset], name: str) -> Preset:
    for p in presets:
        if p.matches(name):
            return p
    known = ", ".join(p.key for p in presets)
    raise KeyError(f"no transfer-function preset named {name!r}; the service has: {known}")
