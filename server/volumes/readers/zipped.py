"""A .zip upload: what it holds decides how it is read.

- one `.mhd` header (+ its data file), or one `.mha` beside other files (a header naming its data
  file; ITK writes both kinds): MetaImage;
- one `.nhdr` header (+ its data file): detached NRRD;
- images (PNG, TIFF, JPEG), perhaps with notes (.txt, .json, ...): an image stack, slices in
  natural file-name order;
- one file of another format (.nii.gz, .nrrd, .mha, .tif, ...), perhaps with notes: that file, copied
  to a server-made temporary name (only its suffix comes from the archive);
- otherwise: a DICOM series (files that are not DICOM, such as a DICOMDIR or notes, are skipped).
Members are read into memory through archive.ZipMembers, with its limits; nothing is extracted.
"""

from __future__ import annotations

import io
import tempfile
from pathlib import Path

from server.errors import BadRequest
from server.volumes.archive import ZipMembers
from server.volumes.readers import Loaded, read_volume, register, suffix_of, supported_suffixes

NOTES = (".txt", ".md", ".json", ".xml", ".csv", ".html", ".pdf")  # may sit beside an image stack


def _data_file(members: ZipMembers, header: str):
    def resolve(name: str) -> bytes:
        found = members.find(name, beside=header)
        if found is None:
            raise BadRequest(
                f"the header {header!r} names the data file {name[:80]!r}, which is not in the archive"
            )
        return members.read(found)

    return resolve


def _one(names: list[str], suffix: str) -> str | None:
    found = [n for n in names if n.lower().endswith(suffix)]
    if len(found) > 1:
        raise BadRequest(
            f"the archive holds {len(found)} {suffix} headers ({', '.join(found[:5])}); upload one volume "
            "at a time"
        )
    return found[0] if found else None


@register(".zip")
def read_zip(path: Path, fields: dict[str, str], max_bytes: int | None) -> Loaded:
    from server.volumes.readers import dicom, images, metaimage, nrrd

    with ZipMembers(path, max_bytes) as members:
        names = members.names
        if not names:
            raise BadRequest("the archive is empty")
        real = [n for n in names if not n.lower().endswith(NOTES)]
        header = _one(names, ".mhd") or (_one(names, ".mha") if len(real) > 1 else None)
        if header:
            return metaimage.read_metaimage(
                members.read(header), fields, max_bytes, _data_file(members, header)
            )
        if header := _one(names, ".nhdr"):
            return nrrd.read_nrrd_file(
                io.BytesIO(members.read(header)), fields, max_bytes, _data_file(members, header)
            )
        single = suffix_of(real[0]) if len(real) == 1 else None
        if single in supported_suffixes() and single not in (".zip", ".dcm"):
            with tempfile.NamedTemporaryFile(suffix=single, dir=path.parent) as tmp:
                tmp.write(members.read(real[0]))
                tmp.flush()
                return read_volume(Path(tmp.name), real[0], fields, max_bytes)
        pictures = images.image_names(names)
        others = [n for n in names if n not in pictures]
        if pictures and all(n.lower().endswith(NOTES) for n in others):
            return images.read_image_stack(members, pictures, fields, max_bytes)
        return dicom.read_datasets(members.read, names, fields, max_bytes)
