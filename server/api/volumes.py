"""The volumes resource: upload, list, metadata, delete, histogram, probe, slices, anatomical reslices."""

from __future__ import annotations

import errno
import json
import os
import shutil
from typing import Annotated, Literal

from fastapi import APIRouter, File, Form, Query, UploadFile
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import Response

from server.api.deps import RenderDep, SettingsDep, StoreDep
from server.api.schemas import Histogram, ProbeRequest, ProbeResult, VolumeInfo, error_responses
from server.errors import BadRequest, InsufficientStorage, VolumeTooLarge
from server.render.service import RendererSnapshot
from server.volumes import gradient, labels, queries, reslice
from server.volumes.model import normalize_array, validate_geometry
from server.volumes.readers import read_files, suffix_of, supported_suffixes
from server.volumes.readers.fields import bool_field

router = APIRouter(prefix="/volumes", tags=["volumes"])

FormStr = Annotated[str | None, Form()]
FrameQuery = Annotated[int, Query(ge=0, description="which frame of a 4-D volume (default 0); 422 outside "
                                  "[0, frames - 1]")]


def _receive(upload: UploadFile, dest, limit: int) -> int:
    """Copy the spooled upload to `dest` in chunks, refusing it once it passes `limit` bytes."""
    total = 0
    upload.file.seek(0)
    try:
        with open(dest, "wb") as out:
            while chunk := upload.file.read(1 << 20):
                total += len(chunk)
                if total > limit:
                    raise VolumeTooLarge(f"the upload is over the limit of {limit} bytes "
                                         "(VOXCAST_MAX_UPLOAD_BYTES)")
                out.write(chunk)
    except OSError as exc:
        if exc.errno in (errno.ENOSPC, errno.EDQUOT):
            raise InsufficientStorage("the server's disk is full; the upload was not stored") from None
        raise
    return total


def _ingest(store, settings, uploads: list[UploadFile], fields: dict[str, str]):
    names = [os.path.basename((u.filename or "").replace("\\", "/")) for u in uploads]
    if not all(names):
        raise BadRequest(f"every file part needs a file name (with an extension naming its format: "
                         f"{', '.join(supported_suffixes())}; DICOM files may have none)")  # fmt: skip
    tmp = store.new_tmp_path()
    try:
        tmp.mkdir()
        files, left = [], settings.max_upload_bytes
        for n, (upload, filename) in enumerate(zip(uploads, names, strict=True)):
            # server-made names: only the suffix comes from the client
            path = tmp / f"part-{n:05d}{suffix_of(filename)}"
            left -= _receive(upload, path, left)
            files.append((path, filename))
        loaded = read_files(files, fields, settings.max_volume_bytes)
        geometry = validate_geometry(loaded.spacing, loaded.origin, loaded.direction)
        data = normalize_array(loaded.data, settings.max_volume_bytes)
        name = fields.get("name") or loaded.name or filename
        is_labels = loaded.is_labels or bool_field(fields, "is_labels")
        segments = None
        if is_labels:
            labels.check_label_data(data)
            segments = labels.segments_of(data, loaded.segments)
        interval = loaded.frame_interval_s if data.ndim == 4 else None
        return store.add(name, data, geometry, is_labels, segments, frame_interval_s=interval)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


MAX_FILE_PARTS = 20_000  # a DICOM folder sent as file parts (as many as a .zip may hold)


@router.post("", status_code=201, response_model=VolumeInfo, summary="Upload a volume",
             form_limits={"max_files": MAX_FILE_PARTS},
             responses=error_responses(400, 401, 413, 415, 422, 503, 507))
async def upload_volume(
    store: StoreDep,
    settings: SettingsDep,
    file: Annotated[list[UploadFile], File(description=(
        "the volume file; its extension names the format (docs/api.md lists them). Several `file` parts "
        f"(up to {MAX_FILE_PARTS}) are one DICOM series, such as a folder, whatever the files are named: "
        "DICOM is recognised by its content and other files among them are skipped. A single file whose "
        "extension names no format is read as DICOM when its content is DICOM."))],
    name: Annotated[str | None, Form(description="the volume's name (default: from the file)")] = None,
    spacing: Annotated[str | None, Form(description="JSON [dx, dy, dz] (formats without geometry)")] = None,
    origin: Annotated[str | None, Form(description="JSON [x, y, z]")] = None,
    direction: Annotated[str | None, Form(description="JSON 3x3, rows; columns are the i, j, k axes")] = None,
    index: Annotated[str | None, Form(description="4-D files: store only this volume (0-based); without it "
                                      "every frame is stored (metadata frames, frame_interval_s)")] = None,
    pixel_spacing: Annotated[str | None, Form(description="image stacks: mm, one number or [dx, dy]")] = None,
    ppi: Annotated[str | None, Form(description="image stacks: pixels per inch")] = None,
    slice_spacing: Annotated[str | None, Form(description="image stacks: mm between slices")] = None,
    dims: Annotated[str | None, Form(description="raw: JSON [nx, ny, nz]")] = None,
    dtype: Annotated[str | None, Form(description="raw: uint8, int8, uint16, int16, float32, ...")] = None,
    byte_order: Annotated[str | None, Form(description="raw: little or big")] = None,
    component: Annotated[str | None, Form(description="colour images: which channel to keep")] = None,
    is_labels: Annotated[str | None, Form(description="true: a label volume (integer labels; "
                                          "a .seg.nrrd always is one)")] = None,
):
    given = dict(name=name, spacing=spacing, origin=origin, direction=direction, index=index,
                 pixel_spacing=pixel_spacing, ppi=ppi, slice_spacing=slice_spacing, dims=dims, dtype=dtype,
                 byte_order=byte_order, component=component, is_labels=is_labels)
    fields = {k: v for k, v in given.items() if v is not None}
    volume = await run_in_threadpool(_ingest, store, settings, list(file), fields)
    return volume.info()


@router.get("", response_model=list[VolumeInfo], summary="List stored volumes (in upload order)",
            responses=error_responses(401, 503))
async def list_volumes(store: StoreDep, renderer: RenderDep):
    gpu = (await renderer.stats()).renderer
    return [_with_gpu(info, gpu) for info in await run_in_threadpool(store.infos)]


@router.get("/{volume_id}", response_model=VolumeInfo, summary="A volume's metadata",
            responses=error_responses(401, 404, 503))
async def get_volume(volume_id: str, store: StoreDep, renderer: RenderDep):
    info = (await run_in_threadpool(store.get, volume_id)).info()
    return _with_gpu(info, (await renderer.stats()).renderer)


def _with_gpu(info: dict, gpu: RendererSnapshot) -> dict:
    """The metadata, with which frames are on the GPU (the snapshot the GL thread published last)."""
    frames = list(gpu.resident_frames.get(info["id"], ()))
    return {**info, "gpu_resident": bool(frames), "gpu_frames": frames}


@router.delete("/{volume_id}", status_code=204, summary="Delete a volume (memory, GPU and disk)",
               responses={204: {"description": "deleted"}, **error_responses(401, 404, 503)})
async def delete_volume(volume_id: str, store: StoreDep):
    await run_in_threadpool(store.delete, volume_id)
    return Response(status_code=204)


@router.get("/{volume_id}/histogram", response_model=Histogram,
            summary="Histogram over the value range, or of the gradient magnitude (of=gradient)",
            responses=error_responses(401, 404, 422, 503))
async def get_histogram(
    volume_id: str,
    store: StoreDep,
    bins: Annotated[int, Query(ge=1, le=65536, description="number of bins, in [1, 65536]")] = 256,
    of: Annotated[Literal["value", "gradient"], Query(
        description="extension: 'gradient' histograms |grad v| (data units per world unit, the gradient of "
        "the trilinear reconstruction at every cell's centre) over [0, its maximum]")] = "value",
    frame: FrameQuery = 0,
):
    volume = (await run_in_threadpool(store.get, volume_id)).at_frame(frame)
    if of == "gradient":
        return await run_in_threadpool(gradient.gradient_histogram, volume, bins)
    return await run_in_threadpool(queries.histogram, volume, bins)


@router.post("/{volume_id}/probe", response_model=ProbeResult, summary="Reconstructed values at world points",
             responses=error_responses(401, 404, 413, 422, 503))
async def probe(volume_id: str, body: ProbeRequest, store: StoreDep):
    volume = (await run_in_threadpool(store.get, volume_id)).at_frame(body.frame)
    values = await run_in_threadpool(queries.probe, volume, body.points, body.interpolation)
    return {"values": values}


@router.get(
    "/{volume_id}/slice",
    summary="One index-aligned slice as PNG, with window/level",
    response_class=Response,
    responses={200: {"content": {"image/png": {}},
                     "description": "8-bit PNG (grey, or RGB with a threshold)"},
               **error_responses(401, 404, 422, 503)},
)
async def get_slice(
    volume_id: str,
    store: StoreDep,
    axis: Annotated[Literal["i", "j", "k"], Query(description="the index axis the slice is normal to: k -> "
                    "rows j, columns i; j -> rows k, columns i; i -> rows k, columns j; row 0 is "
                    "index 0")] = "k",
    index: Annotated[int | None, Query(description="slice index; default the middle one")] = None,
    window: Annotated[float | None, Query(gt=0, description="window width; default the value range")] = None,
    level: Annotated[float | None, Query(description="window centre; default mid-range")] = None,
    threshold: Annotated[float | None, Query(description="tint samples >= threshold red")] = None,
    frame: FrameQuery = 0,
):
    volume = (await run_in_threadpool(store.get, volume_id)).at_frame(frame)
    if index is None:
        index = volume.dims["ijk".index(axis)] // 2
    png = await run_in_threadpool(queries.slice_png, volume, axis, index, window, level, threshold)
    return Response(png, media_type="image/png")


RESLICE_HEADERS = {
    "X-Pixel-Size": {"description": "the pixel size used, mm (the query's pixel_size, or its default)",
                     "schema": {"type": "string"}},
    "X-Slice-Corner": {"description": "JSON [x, y, z]: the world point (mm, RAS) of the top-left pixel's "
                                      "centre",
                       "schema": {"type": "string"}},
    "X-Slice-Axes": {"description": "extension: JSON {\"column\": [dx, dy, dz], \"row\": [dx, dy, dz]}, the "
                     "world vectors from one pixel centre to the next column (right) and the next row "
                     "(down): pixel (row, col) lies at corner + col * column + row * row",
                     "schema": {"type": "string"}},
    "X-Orientation": {"description": "extension: JSON {\"left\", \"right\", \"top\", \"bottom\"}: the "
                      "patient side (R, L, A, P, S, I) at each image edge", "schema": {"type": "string"}},
}


@router.get(
    "/{volume_id}/reslice",
    summary="An anatomical (axial, coronal, sagittal) slice of the RAS world as PNG",
    description=(
        "A slice through the world (RAS) frame, whatever the volume's index order or orientation (contract "
        "v2). The image covers the plane's cut through the world-axis-aligned bounding box [lo, hi] of the "
        "volume's corner samples: on each in-plane axis `floor((hi - lo) / pixel_size + 1e-6) + 1` pixel "
        "centres at `lo + n pixel_size`. Display (radiological): axial - image left = patient right (+x), "
        "top = anterior (+y); coronal - left = patient right, top = superior (+z); sagittal - left = "
        "anterior, top = superior. `neurological` mirrors axial and coronal left-right. Each pixel is the "
        "volume reconstructed at its centre (as `probe`), then windowed like `slice`; points outside the "
        "volume's domain are black. 422 for a position outside the box or an image over "
        "VOXCAST_MAX_IMAGE_PIXELS pixels."
    ),
    response_class=Response,
    responses={200: {"content": {"image/png": {}}, "headers": RESLICE_HEADERS,
                     "description": "8-bit PNG (grey, or RGB with a threshold), row 0 at the top"},
               **error_responses(401, 404, 422, 503)},
)
async def get_reslice(
    volume_id: str,
    store: StoreDep,
    settings: SettingsDep,
    plane: Annotated[Literal["axial", "coronal", "sagittal"], Query(description="the world plane: axial "
                     "(normal z), coronal (normal y) or sagittal (normal x)")],
    position: Annotated[float | None, Query(description="world coordinate (mm) along the plane's normal: z "
                        "for axial, y for coronal, x for sagittal; inside the volume's bounding box; "
                        "default its centre")] = None,
    pixel_size: Annotated[float | None, Query(gt=0, description="mm per pixel; default the volume's smallest "
                          "spacing")] = None,
    convention: Annotated[Literal["radiological", "neurological"], Query(
        description="radiological: patient right on the image's left (axial, coronal); neurological: "
        "mirrored")] = "radiological",
    interpolation: Annotated[Literal["linear", "nearest"], Query(description="trilinear or nearest sample, "
                             "as for probe")] = "linear",
    window: Annotated[float | None, Query(gt=0, description="window width; default the value range")] = None,
    level: Annotated[float | None, Query(description="window centre; default mid-range")] = None,
    threshold: Annotated[float | None, Query(description="tint samples >= threshold red")] = None,
    frame: FrameQuery = 0,
):
    volume = (await run_in_threadpool(store.get, volume_id)).at_frame(frame)
    grid = reslice.reslice_grid(volume, plane, position, pixel_size, convention, settings.max_image_pixels)
    png = await run_in_threadpool(reslice.reslice_png, volume, grid, interpolation, window, level, threshold)
    headers = {
        "X-Pixel-Size": repr(grid.pixel_size),
        "X-Slice-Corner": json.dumps(list(grid.corner)),
        "X-Slice-Axes": json.dumps({"column": list(grid.column_step), "row": list(grid.row_step)}),
        "X-Orientation": json.dumps(grid.orientation),
    }
    return Response(png, media_type="image/png", headers=headers)
