"""Peer comparison with VTK: `voxcast-bench --peer cpu,gpu` (the optional extra `peer`: pip install vtk).

For each benchmark scene it sweeps the sample distance of voxcast and of VTK's volume mappers on the SAME
volume, transfer function, camera, background, shading coefficients and sample distances, measures each
frame's error against the converged float64 reference (server/core/reference.py) and its warm time, and
reports the time each renderer needs AT EQUAL ERROR: every renderer's (error, time) points are reduced
to their Pareto front (the fastest frame at or below each error) and interpolated log-log at a common
error level: 1.1 times the larger of the two renderers' smallest errors (or `--peer-error`).

Fairness rules:
- VTK reads back only 8-bit RGB frames, so voxcast's float frame is quantised to 8 bits as its PNG
  output is; the error is the RMSE over RGB (no alpha) of [0, 1] values, for both. 8-bit quantisation
  alone costs ~1.1e-3 RMSE, a floor for both.
- Both sweep their reduced-resolution modes too, at the same factors: voxcast's `quality: "interactive"`
  with `resolution_scale` 1/2, 1/4 and 1/8 (upscaled bilinearly on the server), VTK's
  ImageSampleDistance 2, 4 and 8 (every mapper; VTK upscales its own way). The still-only voxcast time is
  shown as well.
- Times (bench/peer_run.py has the protocol: rounds, the peers interleaved, medians): VTK's Render()
  plus the read-back; voxcast's whole HTTP request (the service plans, draws, reads back, upscales when
  interactive, encodes npy; the client reads and parses the body). Also the CPU time per frame (VTK: the
  bench process, all threads: VTK's workers and llvmpipe's; voxcast: the service process, all threads,
  plus the client's), which load inflates far less than wall time; both renderers use every core, so on
  an idle host the two ratios agree.
  The first frame after a setting changes (VTK: upload, its gradient pre-computation; voxcast: upload,
  brick grids) is not counted; VTK's is reported in peer.json.
- VTK's CPU mapper is vtkFixedPointVolumeRayCastMapper (all cores; 8-bit-quantised gradients, space
  leaping, early termination at 1 - 1/255 opacity); the GPU mapper is vtkOpenGLGPUVolumeRayCastMapper,
  on whatever GL the wheel's EGL finds (llvmpipe on a CPU-only host). Both render offscreen through the
  wheel's EGL window (vtkEGLRenderWindow); VTK prints one harmless X warning first.
- VTK ignores the contract's specifics it lacks: the CPU mapper ignores a direction matrix (the bench's
  volumes have identity directions), neither does the contract's |N.L| two-sided shading exactly, and
  the CPU mapper has no isosurface mode (isosurface scenes are compared with the GPU mapper only).
  Such model differences show up as a floor in VTK's error, which the equal-error level respects.
"""

from __future__ import annotations

import itertools
import math
import time

import numpy as np

from server.api.schemas import Scene


def vtk_version() -> str | None:
    try:
        import vtk
    except ImportError:
        return None
    return vtk.vtkVersion.GetVTKVersion()


def quantise(rgb: np.ndarray) -> np.ndarray:
    """What an 8-bit frame holds: round(255 v) / 255 of the clamped value."""
    return np.round(np.clip(rgb, 0.0, 1.0) * 255.0) / 255.0


def rgb_rmse(img: np.ndarray, ref: np.ndarray) -> float:
    return float(np.sqrt(np.mean((img[..., :3] - ref[..., :3]) ** 2)))


class VTKPeer:
    """One offscreen VTK render window with a volume, for `mapper` = "cpu" or "gpu"."""

    def __init__(self, mapper: str, width: int, height: int):
        import vtk

        self.vtk = vtk
        self.kind = mapper
        self.window = vtk.vtkRenderWindow()
        self.window.SetOffScreenRendering(1)
        self.window.SetMultiSamples(0)
        self.window.SetSize(width, height)
        self.renderer = vtk.vtkRenderer()
        # The contract's light: one white headlight (L = V), with a WHITE ambient colour. VTK's automatic
        # light has a black ambient colour, with which the CPU mapper drops the ambient term altogether
        # (measured: shaded CT phantom RMSE 5.9e-2 with it, 1.1e-2 with this light; the GPU mapper is
        # unaffected).
        light = vtk.vtkLight()
        light.SetLightTypeToHeadlight()
        light.SetAmbientColor(1.0, 1.0, 1.0)
        light.SetDiffuseColor(1.0, 1.0, 1.0)
        light.SetSpecularColor(1.0, 1.0, 1.0)
        light.SetIntensity(1.0)
        self.renderer.AutomaticLightCreationOff()
        self.renderer.AddLight(light)
        self.window.AddRenderer(self.renderer)
        self.grab = vtk.vtkWindowToImageFilter()
        self.grab.SetInput(self.window)
        self.grab.SetInputBufferTypeToRGB()
        self.grab.ReadFrontBufferOff()
        self.volume = None
        self._image_key = None
        self._setup_key = None

    @property
    def window_class(self) -> str:
        return self.window.GetClassName()

    @property
    def gl_renderer(self) -> str:
        caps = self.window.ReportCapabilities() or ""
        for line in caps.splitlines():
            if "renderer string" in line.lower():
                return line.split(":", 1)[1].strip()
        return "?"

    def _image(self, data: np.ndarray, geometry):
        from vtk.util import numpy_support

        img = self.vtk.vtkImageData()
        nz, ny, nx = data.shape
        img.SetDimensions(nx, ny, nz)
        img.SetSpacing(*geometry.spacing)
        img.SetOrigin(*geometry.origin)
        arr = numpy_support.numpy_to_vtk(np.ascontiguousarray(data).ravel(), deep=True)
        img.GetPointData().SetScalars(arr)
        return img

    def setup(self, key: str, data: np.ndarray, geometry, scene: Scene, sample_distance: float,
              image_sample_distance: float = 1.0) -> None:
        """The scene at this sample distance; image_sample_distance > 1 is VTK's own reduced-resolution
        ray casting (its interactive mode), the counterpart of voxcast's quality "interactive"."""
        vtk = self.vtk
        if not np.allclose(np.asarray(geometry.direction, dtype=float), np.eye(3)):
            raise ValueError("the VTK peer supports identity directions only (the CPU mapper ignores them)")
        same = (key, scene.mode, scene.transfer_function, scene.shading, scene.interpolation, scene.camera,
                scene.background, scene.iso_value)
        if self.volume is not None and same == self._setup_key:
            # only the distances change: keep the mapper (and what it precomputed, e.g. the CPU mapper's
            # gradients), so a sweep does not pay a first frame per point
            self._distances(self.volume.GetMapper(), sample_distance, image_sample_distance)
            return
        self._setup_key = same
        if self.volume is None or self._image_key != key:
            if self.volume is not None:
                self.renderer.RemoveVolume(self.volume)
            self.image = self._image(data, geometry)
            self._image_key = key
        if self.kind == "cpu":
            mapper = vtk.vtkFixedPointVolumeRayCastMapper()
        else:
            mapper = vtk.vtkOpenGLGPUVolumeRayCastMapper()
            mapper.SetUseJittering(0)
        mapper.SetInputData(self.image)
        mapper.SetAutoAdjustSampleDistances(0)
        self._distances(mapper, sample_distance, image_sample_distance)
        blend = {"composite": mapper.SetBlendModeToComposite, "mip": mapper.SetBlendModeToMaximumIntensity,
                 "minip": mapper.SetBlendModeToMinimumIntensity,
                 "average": mapper.SetBlendModeToAverageIntensity,
                 "isosurface": getattr(mapper, "SetBlendModeToIsoSurface", None)}[scene.mode]
        if blend is None:
            raise ValueError(f"VTK's {self.kind} mapper has no {scene.mode} mode")
        blend()

        tf = scene.transfer_function
        prop = vtk.vtkVolumeProperty()
        color = vtk.vtkColorTransferFunction()
        for v, r, g, b in tf.color:
            color.AddRGBPoint(v, r, g, b)
        opacity = vtk.vtkPiecewiseFunction()
        for v, a in tf.opacity:
            opacity.AddPoint(v, a)
        prop.SetColor(color)
        prop.SetScalarOpacity(opacity)
        prop.SetScalarOpacityUnitDistance(tf.unit_distance)
        if scene.interpolation == "linear":
            prop.SetInterpolationTypeToLinear()
        else:
            prop.SetInterpolationTypeToNearest()
        if scene.mode == "isosurface":
            prop.GetIsoSurfaceValues().SetValue(0, float(scene.iso_value))
        sh = scene.shading
        if sh is not None:
            prop.ShadeOn()
            prop.SetAmbient(sh.ambient)
            prop.SetDiffuse(sh.diffuse)
            prop.SetSpecular(sh.specular)
            prop.SetSpecularPower(sh.shininess)
        else:
            prop.ShadeOff()
        volume = vtk.vtkVolume()
        volume.SetMapper(mapper)
        volume.SetProperty(prop)
        if self.volume is not None:
            self.renderer.RemoveVolume(self.volume)
        self.renderer.AddVolume(volume)
        self.volume = volume

        cam = scene.camera
        c = self.renderer.GetActiveCamera()
        c.SetPosition(*cam.position)
        c.SetFocalPoint(*cam.target)
        c.SetViewUp(*cam.up)
        c.SetViewAngle(cam.fov_deg)  # vertical, as the contract's
        self.renderer.SetBackground(*scene.background)
        self.renderer.ResetCameraClippingRange()

    def _distances(self, mapper, sample_distance: float, image_sample_distance: float) -> None:
        mapper.SetImageSampleDistance(image_sample_distance)
        if self.kind == "cpu":
            mapper.SetMinimumImageSampleDistance(image_sample_distance)
            mapper.SetMaximumImageSampleDistance(image_sample_distance)
            mapper.SetInteractiveSampleDistance(sample_distance)
        mapper.SetSampleDistance(sample_distance)
        mapper.Modified()

    def frame(self) -> tuple[np.ndarray, float, float]:
        """Render and read back: (float64 (H, W, 3) in [0, 1], row 0 at the top; wall ms; CPU ms of the
        whole process, every thread)."""
        from vtk.util import numpy_support

        t, c = time.perf_counter(), time.process_time()
        self.renderer.GetActiveCamera().Modified()
        self.window.Render()
        self.grab.Modified()
        self.grab.Update()
        ms, cpu = (time.perf_counter() - t) * 1e3, (time.process_time() - c) * 1e3
        out = self.grab.GetOutput()
        w, h, _ = out.GetDimensions()
        rgb = numpy_support.vtk_to_numpy(out.GetPointData().GetScalars()).reshape(h, w, -1)[::-1, :, :3]
        return rgb.astype(np.float64) / 255.0, ms, cpu

    def close(self) -> None:
        self.window.Finalize()


def pareto(points: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """(error, ms) points reduced to those no other point beats in both; sorted by error."""
    front: list[tuple[float, float]] = []
    for e, t in sorted(points):
        if not front or t < front[-1][1]:
            front.append((e, t))
    return front


def time_at_error(points: list[tuple[float, float]], level: float) -> float | None:
    """The time needed for error `level`: log-log interpolation on the Pareto front; None when no point
    reaches it; beyond the coarsest point, that point's time (it is the fastest and meets the level)."""
    front = pareto(points)
    if not front or level < front[0][0]:
        return None
    for (e0, t0), (e1, t1) in itertools.pairwise(front):
        if e0 <= level <= e1:
            if e1 == e0:
                return t1
            w = (math.log(level) - math.log(e0)) / (math.log(e1) - math.log(e0))
            return math.exp(math.log(t0) + w * (math.log(t1) - math.log(t0)))
    return front[-1][1]
