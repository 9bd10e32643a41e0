"""DICOM through pydicom: a series of slice files (in a .zip, or several file parts), or one multi-frame file.

A dynamic series whose files carry TemporalPositionIdentifier is 4-D: each temporal position is one frame,
planned as below on its own and required to lie on the same grid; TriggerTime (ms) gives the frame interval.

Geometry, per PS3.3 C.7.6.2 (Image Plane):
- `ImageOrientationPatient` = [row direction, column direction]: the first triple is the direction in which
  the COLUMN index grows along a row, i.e. our i axis; the second is our j axis (rows). The slice normal
  n = i x j is the k axis: slices are sorted by `ImagePositionPatient . n`, so D = [i, j, n] is right-handed.
- `PixelSpacing` = [row spacing (between rows, along j), column spacing (along i)]: spacing =
  [ps[1], ps[0], dz].
- dz comes from the slice positions, never `SliceThickness`. Positions are rounded by scanners, so each may
  sit up to 1e-3 dz (relative) off the fitted line; more than that (a missing slice, uneven gaps) is refused,
  and so are slices shifted in-plane (a gantry tilt: the grid would be sheared).
- The patient frame is LPS; origin and axes are converted to RAS (x and y change sign).
Values: `RescaleSlope`/`RescaleIntercept` are applied per slice (CT becomes Hounsfield units). Integral
rescales whose range fits are stored as int16 (else uint16); other rescales as float32; no rescale keeps the
stored type. Photometric interpretation (MONOCHROME1's display inversion) and VOI windows are display
matters and are not applied. Colour data becomes luminance unless `component` picks a channel.
Compressed transfer syntaxes decode when pydicom has a decoder for them installed (JPEG baseline and
JPEG 2000 through Pillow / pylibjpeg-openjpeg, RLE natively; JPEG lossless and JPEG-LS with the optional
pylibjpeg-libjpeg); others are refused with the syntax's name.
"""

from __future__ import annotations

import io
import posixpath
import warnings
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from server.errors import BadRequest, InvalidRequest, UnsupportedFormat
from server.volumes.readers import Loaded, register
from server.volumes.readers.fields import check_claim, lps_to_ras

JITTER = 1e-3  # relative tolerance of slice positions against their fitted line
ORIENTATION_TOL = 1e-4
DICOMDIR_CLASS = "1.2.840.10008.1.3.10"
# suffixes of files that sit beside a series and are never probed as preamble-less DICOM
NOT_DICOM = (".txt", ".md", ".json", ".xml", ".csv", ".html", ".htm", ".pdf", ".png", ".jpg", ".jpeg", ".gif",
             ".bmp", ".ini", ".log", ".zip", ".exe", ".bat", ".sh", ".inf", ".js", ".css", ".ico")
PROBE_BYTES = 1 << 20  # enough for any header before the pixel data


def is_dicom(path: Path) -> bool:
    """Whether a file is DICOM by its content: the 'DICM' mark after the 128-byte preamble, or (files written
    without it) a dataset pydicom can parse from its first bytes that describes an image or
    names its class."""
    with open(path, "rb") as f:
        head = f.read(PROBE_BYTES)
    if head[128:132] == b"DICM":
        return True
    try:
        ds = _dcmread(head, path.name + ".dcm", headers_only=True)
    except BadRequest:
        return False
    return ds is not None


@dataclass
class Frame:
    """One 2-D image of the series: where its pixels come from and where it lies."""

    source: str  # archive member (or file) name
    frame: int | None  # frame number in a multi-frame file
    position: np.ndarray  # ImagePositionPatient, LPS
    orientation: np.ndarray  # ImageOrientationPatient (6)
    pixel_spacing: np.ndarray  # [row spacing, column spacing]
    slope: float
    intercept: float
    temporal: str | None = None  # TemporalPositionIdentifier: which frame of a 4-D series
    trigger_ms: float | None = None  # TriggerTime, ms (the frame interval)


def _dcmread(data: bytes, name: str, headers_only: bool):
    import pydicom
    from pydicom.errors import InvalidDicomError

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # real files carry many non-conformant values pydicom warns about
        try:
            return pydicom.dcmread(io.BytesIO(data), stop_before_pixels=headers_only)
        except InvalidDicomError:
            # files written without the 128-byte preamble are common, under any name (scanners write
            # 1.2.840.113619.2.55.3.1234 or IM0001): probe the content, except for names of other formats
            ext = posixpath.splitext(name)[1].lower()
            if ext in NOT_DICOM:
                return None
            try:
                ds = pydicom.dcmread(io.BytesIO(data), stop_before_pixels=headers_only, force=True)
            except Exception:
                return None
            if "SOPClassUID" not in ds and "Rows" not in ds:
                return None
            if "TransferSyntaxUID" not in ds.file_meta:  # a bare dataset: say how it was encoded
                implicit, little = ds.original_encoding
                ds.file_meta.TransferSyntaxUID = (
                    pydicom.uid.ImplicitVRLittleEndian
                    if implicit
                    else (pydicom.uid.ExplicitVRLittleEndian if little else pydicom.uid.ExplicitVRBigEndian)
                )
            return ds
        except Exception as exc:
            raise BadRequest(f"{name} is not a readable DICOM file (truncated?): {exc}") from None


def _floats(ds, keyword: str, count: int, where: str) -> np.ndarray:
    value = ds.get(keyword)
    try:
        arr = np.asarray([float(v) for v in value], dtype=np.float64)
    except (TypeError, ValueError):
        arr = np.empty(0)
    if arr.size != count or not np.all(np.isfinite(arr)):
        raise InvalidRequest(f"{where} has no valid {keyword} ({count} numbers needed); got {value!r:.80}")
    return arr


def _rescale(ds) -> tuple[float, float]:
    try:
        return float(ds.get("RescaleSlope", 1) or 1), float(ds.get("RescaleIntercept", 0) or 0)
    except (TypeError, ValueError):
        return 1.0, 0.0


def _frames(ds, name: str) -> list[Frame]:
    """The positioned frames of one dataset: itself, or each frame of an enhanced multi-frame object."""
    nframes = int(ds.get("NumberOfFrames", 1) or 1)
    if nframes == 1 and "ImagePositionPatient" in ds:
        slope, inter = _rescale(ds)
        temporal = ds.get("TemporalPositionIdentifier")
        try:
            trigger = float(ds.get("TriggerTime")) if ds.get("TriggerTime") not in (None, "") else None
        except (TypeError, ValueError):
            trigger = None
        return [Frame(name, None, _floats(ds, "ImagePositionPatient", 3, name),
                      _floats(ds, "ImageOrientationPatient", 6, name), _floats(ds, "PixelSpacing", 2, name),
                      slope, inter, None if temporal in (None, "") else str(temporal), trigger)]  # fmt: skip
    shared = ds.get("SharedFunctionalGroupsSequence", [None])[0]
    per = ds.get("PerFrameFunctionalGroupsSequence")
    if per is None or len(per) != nframes:
        raise InvalidRequest(
            f"{name} has {nframes} frames but no per-frame positions (PerFrameFunctionalGroupsSequence)"
        )

    def item(group, seq):
        for g in (group, shared):
            if g is not None and seq in g and len(g[seq].value):
                return g[seq].value[0]
        return None

    out = []
    for f, group in enumerate(per):
        where = f"{name} frame {f}"
        pos, ori, meas, pvt = (
            item(group, s)
            for s in (
                "PlanePositionSequence",
                "PlaneOrientationSequence",
                "PixelMeasuresSequence",
                "PixelValueTransformationSequence",
            )
        )
        if pos is None or ori is None or meas is None:
            raise InvalidRequest(f"{where} lacks its plane position, orientation or pixel measures")
        slope, inter = _rescale(pvt) if pvt is not None else _rescale(ds)
        out.append(Frame(name, f, _floats(pos, "ImagePositionPatient", 3, where),
                         _floats(ori, "ImageOrientationPatient", 6, where),
                         _floats(meas, "PixelSpacing", 2, where),
                         slope, inter))  # fmt: skip
    return out


def _describe(ds, count: int) -> str:
    return (f"{ds.get('SeriesInstanceUID', '?')} (series {ds.get('SeriesNumber', '?')}, "
            f"{ds.get('Modality', '?')}, "
            f"{str(ds.get('SeriesDescription', '')).strip() or 'no description'!r}, "
            f"{count} images)")  # fmt: skip


def plan_series(frames: list[Frame]) -> tuple[list[Frame], list[float], list[float], np.ndarray]:
    """Sort the frames along the slice normal; spacing, origin (LPS) and D (LPS) of the grid they form."""
    if len(frames) < 2:
        raise InvalidRequest(
            "the DICOM upload holds a single image; a volume needs at least 2 slices (upload every file of "
            "the series: a folder, several file parts in one POST, or a .zip)"
        )
    ori = frames[0].orientation
    for f in frames:
        if np.max(np.abs(f.orientation - ori)) > ORIENTATION_TOL:
            raise InvalidRequest(
                f"the slices have differing orientations ({f.source}: {f.orientation.tolist()} vs "
                f"{ori.tolist()}); one stack needs one orientation"
            )
        if np.max(np.abs(f.pixel_spacing - frames[0].pixel_spacing)) > 1e-6 * frames[0].pixel_spacing.max():
            raise InvalidRequest(
                f"the slices have differing PixelSpacing ({f.source}: {f.pixel_spacing.tolist()} vs "
                f"{frames[0].pixel_spacing.tolist()})"
            )
    d = np.stack([ori[:3], ori[3:], np.cross(ori[:3], ori[3:])], axis=1)
    err = float(np.max(np.abs(d.T @ d - np.eye(3))))
    if err > 1e-3:
        raise InvalidRequest(
            f"ImageOrientationPatient {ori.tolist()} is not two orthonormal vectors (error {err:.2g})"
        )
    u, _, vt = np.linalg.svd(d)
    d = u @ vt  # the nearest orthonormal matrix: removes the rounding of the printed cosines only
    normal = d[:, 2]
    s = np.array([f.position @ normal for f in frames])
    order = np.argsort(s, kind="stable")
    frames, s = [frames[i] for i in order], s[order]
    gaps = np.diff(s)
    if np.any(gaps <= 1e-6 * max(abs(s[-1] - s[0]), 1.0)):
        k = int(np.argmin(gaps))
        raise InvalidRequest(f"two slices lie at the same position ({frames[k].source} and "
                             f"{frames[k + 1].source}, {s[k]:.4f} mm along the normal): a series with "
                             "several images per position is one volume per time point only when its files "
                             "say which (TemporalPositionIdentifier); echoes or other repeats are not one "
                             "volume")  # fmt: skip
    k_idx = np.arange(len(s))
    dz, s0 = np.polyfit(k_idx, s, 1)
    resid = s - (s0 + dz * k_idx)
    if np.max(np.abs(resid)) > JITTER * dz:
        values, counts = np.unique(np.round(gaps, 3), return_counts=True)
        listed = ", ".join(f"{v:g} mm x{c}" for v, c in zip(values[:6], counts[:6], strict=False))
        worst = int(np.argmax(np.abs(gaps - np.median(gaps))))
        raise InvalidRequest(
            f"the slice gaps are not uniform ({listed}; e.g. {gaps[worst]:.4g} mm between "
            f"{frames[worst].source} and {frames[worst + 1].source}, a missing slice?): a volume needs "
            "evenly spaced slices"
        )
    p = np.stack([f.position for f in frames])
    inplane = p - np.outer(p @ normal, normal)
    drift = float(np.max(np.linalg.norm(inplane - inplane[0], axis=1)))
    if drift > max(0.02 * float(frames[0].pixel_spacing.min()), JITTER * dz * len(s)):
        raise InvalidRequest(f"the slices shift in-plane by up to {drift:.3g} mm along the stack (gantry "
                             f"tilt?): the grid would be sheared; resample the series first")  # fmt: skip
    ps = frames[0].pixel_spacing
    return frames, [float(ps[1]), float(ps[0]), float(dz)], frames[0].position.tolist(), d


def _value_type(frames: list[Frame], ds) -> np.dtype:
    """The stored dtype: the file's own without rescale; int16/uint16 for integral rescales that fit."""
    bits = int(ds.get("BitsStored", ds.get("BitsAllocated", 16)))
    signed = int(ds.get("PixelRepresentation", 0)) == 1
    raw = np.dtype(f"{'i' if signed else 'u'}{max(1, int(ds.get('BitsAllocated', 16)) // 8)}")
    if all(f.slope == 1 and f.intercept == 0 for f in frames):
        return raw
    if not all(float(f.slope).is_integer() and float(f.intercept).is_integer() for f in frames):
        return np.dtype(np.float32)
    lo, hi = (-(2 ** (bits - 1)), 2 ** (bits - 1) - 1) if signed else (0, 2**bits - 1)
    ends = [v * f.slope + f.intercept for f in frames for v in (lo, hi)]
    for t in (np.int16, np.uint16):
        if np.iinfo(t).min <= min(ends) and max(ends) <= np.iinfo(t).max:
            return np.dtype(t)
    return np.dtype(np.int32)  # narrowed by the actual range at the end (else float32 when stored)


def _check_decodable(ds, name: str) -> None:
    from pydicom.pixels import get_decoder

    syntax = ds.file_meta.get("TransferSyntaxUID") if hasattr(ds, "file_meta") else None
    if syntax is None or not syntax.is_compressed:
        return
    try:
        decoder = get_decoder(syntax)
    except NotImplementedError:
        raise UnsupportedFormat(f"{name} uses the transfer syntax {syntax.name} ({syntax}), which no "
                                f"installed decoder reads; export the series uncompressed"
                                ) from None  # fmt: skip
    if not decoder.is_available:
        raise UnsupportedFormat(f"{name} uses the transfer syntax {syntax.name} ({syntax}); its decoder is "
                                f"not installed on this server ({'; '.join(decoder.missing_dependencies)}); "
                                f"export the series uncompressed, or as JPEG 2000")  # fmt: skip


def read_datasets(read, names: list[str], fields: dict[str, str], max_bytes: int | None) -> Loaded:
    """A volume from the DICOM files `names`; `read(name) -> bytes`. Non-DICOM files are skipped."""
    from server.volumes.readers.images import pick_component

    # pass 1: headers only; group by series
    series: dict[str, list] = defaultdict(list)
    for name in names:
        ds = _dcmread(read(name), name, headers_only=True)
        if ds is None or getattr(ds, "file_meta", {}).get("MediaStorageSOPClassUID", "") == DICOMDIR_CLASS:
            continue
        if "Rows" not in ds or "Columns" not in ds:
            continue  # not an image (structured report, presentation state, ...)
        series[str(ds.get("SeriesInstanceUID", ""))].append((name, ds))
    if not series:
        raise BadRequest(f"no DICOM images found among the {len(names)} files")
    if len(series) > 1:
        listed = "; ".join(_describe(v[0][1], len(v)) for v in series.values())
        raise InvalidRequest(
            f"the upload mixes {len(series)} DICOM series: {listed}; upload one series at a time"
        )
    items = next(iter(series.values()))
    first = items[0][1]
    for name, ds in items:
        for key in ("Rows", "Columns", "BitsAllocated", "PixelRepresentation", "SamplesPerPixel"):
            if ds.get(key) != first.get(key):
                raise InvalidRequest(
                    f"the slices differ in {key} ({name}: {ds.get(key)}, {items[0][0]}: {first.get(key)})"
                )
    if len(items) > 1 and any(int(ds.get("NumberOfFrames", 1) or 1) > 1 for _, ds in items):
        raise InvalidRequest(
            "the series mixes several multi-frame files; upload one multi-frame file, or single-frame slices"
        )

    found: list[Frame] = [f for name, ds in items for f in _frames(ds, name)]
    times, spacing, origin, d = plan_frames(found)
    frames = [f for stack in times for f in stack]
    dtype = _value_type(frames, first)
    ny, nx = int(first.Rows), int(first.Columns)
    check_claim(
        nx * ny * len(frames),
        min(dtype.itemsize, 4),
        max_bytes,
        f"DICOM series ({len(frames)} slices of {nx}x{ny})",
    )
    _check_decodable(first, items[0][0])

    # pass 2: pixels, slice by slice, into the sorted grid ((frames, nz, ny, nx) for a temporal series)
    nz = len(times[0])
    out = np.empty((len(times), nz, ny, nx), dtype=dtype)
    slot = {(f.source, f.frame): (t, k) for t, stack in enumerate(times) for k, f in enumerate(stack)}
    for name, _ in items:
        ds = _dcmread(read(name), name, headers_only=False)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                pixels = ds.pixel_array
        except Exception as exc:
            raise BadRequest(f"the pixel data of {name} could not be decoded (truncated?): {exc}") from None
        if int(ds.get("NumberOfFrames", 1) or 1) == 1:
            pixels = pixels[None]
        if int(ds.get("SamplesPerPixel", 1)) > 1:
            pixels = pick_component(pixels, fields, "DICOM image")
        if pixels.shape[1:] != (ny, nx):
            raise BadRequest(
                f"the pixel data of {name} has shape {list(pixels.shape)}; its header says {ny}x{nx}"
            )
        for f_index, plane in enumerate(pixels):
            t, k = slot.get((name, None), slot.get((name, f_index)))
            f = times[t][k]
            k = (t, k)
            if f.slope == 1 and f.intercept == 0:
                out[k] = plane
            elif out.dtype.kind in "iu":  # an integral rescale (see _value_type): exact in int32
                v = plane.astype(np.int32) * int(f.slope) + int(f.intercept)
                info = np.iinfo(out.dtype)
                if v.size and (v.min() < info.min or v.max() > info.max):
                    out = out.astype(np.int32)  # values beyond BitsStored: widen, narrowed again below
                out[k] = v
            else:
                out[k] = plane.astype(np.float64) * f.slope + f.intercept
    if out.dtype == np.int32:
        for t in (np.int16, np.uint16):
            if out.size and np.iinfo(t).min <= out.min() and out.max() <= np.iinfo(t).max:
                out = out.astype(t)
                break
    origin, direction = lps_to_ras(origin, d)
    name = str(first.get("SeriesDescription", "")).strip() or None
    if len(times) == 1:
        return Loaded(out[0], spacing, origin, direction, name=name)
    return Loaded(out, spacing, origin, direction, name=name, frame_interval_s=_interval(times))


def plan_frames(frames: list[Frame]) -> tuple[list[list[Frame]], list[float], list[float], np.ndarray]:
    """plan_series for each temporal position of a 4-D series (TemporalPositionIdentifier), in its order;
    a series without (or with one) temporal position is one stack. Every position must give the same grid."""
    ids = {f.temporal for f in frames}
    if len(ids) <= 1 or None in ids:
        stack, spacing, origin, d = plan_series(frames)
        return [stack], spacing, origin, d
    order = sorted(ids, key=lambda v: (0, float(v), v) if _is_number(v) else (1, 0.0, v))
    plans = [plan_series([f for f in frames if f.temporal == t]) for t in order]
    _, spacing, origin, d = plans[0]
    for t, (stack, sp, org, dd) in zip(order, plans, strict=True):
        same = (len(stack) == len(plans[0][0]) and np.allclose(sp, spacing, rtol=1e-3)
                and np.allclose(org, origin, atol=1e-3 * max(spacing)) and np.allclose(dd, d, atol=1e-4))
        if not same:
            raise InvalidRequest(
                "the temporal positions of the series lie on different grids (TemporalPositionIdentifier "
                f"{t}: {len(stack)} slices from {np.round(org, 3).tolist()} vs {len(plans[0][0])} from "
                f"{np.round(origin, 3).tolist()} at {order[0]}); every time point needs the same slices"
            )
    return [p[0] for p in plans], spacing, origin, d


def _is_number(value: str) -> bool:
    try:
        float(value)
    except ValueError:
        return False
    return True


def _interval(times: list[list[Frame]]) -> float | None:
    """Seconds between time points from TriggerTime (ms), when every slice has one; else None."""
    if any(f.trigger_ms is None for stack in times for f in stack):
        return None
    means = np.array([np.mean([f.trigger_ms for f in stack]) for stack in times])
    steps = np.diff(means)
    return float(np.median(steps)) / 1e3 if np.all(steps > 0) else None


@register(".dcm")
def read_dcm(path: Path, fields: dict[str, str], max_bytes: int | None) -> Loaded:
    """One DICOM file: a multi-frame (enhanced) image; a single slice is refused by plan_series."""
    data = path.read_bytes()
    return read_datasets(lambda _: data, ["upload.dcm"], fields, max_bytes)
