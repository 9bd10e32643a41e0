"""Safe reading of uploaded .zip archives (DICOM series, image stacks, .mhd + raw, .nhdr + data).

Members are read into memory, never extracted: names taken from the archive are labels for matching (a
header's data-file name, the natural order of slices), not paths on this machine. Before any member is
read, the archive is refused when it has too many entries (400), when its members together claim more
uncompressed bytes than a volume of the size limit could need (413), or when one member's compression
ratio is beyond what real image data reaches (400, a zip bomb). zipfile stops each member at its declared
size and checks its CRC, so the declared sizes bound what is actually inflated.
"""

from __future__ import annotations

import posixpath
import zipfile
from pathlib import Path
from typing import Self

from server.errors import BadRequest, VolumeTooLarge

MAX_ENTRIES = 20_000  # a thin-slice CT series has a few thousand files
MAX_RATIO = 500  # deflate peaks near 1030:1; real slices sit far below, but near-empty masks reach ~500:1
RATIO_FLOOR = 1 << 20  # small members (headers) may compress as they like
# Sources may be wider than what is stored (RGB slices -> luminance, float64 -> float32), plus headers.
SOURCE_FACTOR = 4
HEADER_ALLOWANCE = 64 << 20


def _ignored(name: str) -> bool:
    """Directory entries and the litter of desktop archivers (__MACOSX/, .DS_Store, ._resource forks)."""
    parts = name.split("/")
    return (
        name.endswith("/") or parts[0] == "__MACOSX" or parts[-1].startswith(".") or parts[-1] == "Thumbs.db"
    )


class ZipMembers:
    """The usable members of an uploaded zip: `names` (in archive order) and bounded `read(name)`."""

    def __init__(self, path: Path, max_bytes: int | None):
        try:
            self._zip = zipfile.ZipFile(path)
        except (zipfile.BadZipFile, OSError) as exc:
            raise BadRequest(f"not a readable .zip archive: {exc}") from None
        infos = self._zip.infolist()
        if len(infos) > MAX_ENTRIES:
            raise BadRequest(f"the archive has {len(infos)} entries; at most {MAX_ENTRIES} are accepted")
        self._infos = {i.filename: i for i in infos if not _ignored(i.filename)}
        limit = None if max_bytes is None else SOURCE_FACTOR * max_bytes + HEADER_ALLOWANCE
        total = 0
        for info in self._infos.values():
            if info.flag_bits & 0x1:
                raise BadRequest(
                    f"the archive member {info.filename!r} is encrypted; upload an unencrypted .zip"
                )
            total += info.file_size
            if info.file_size > RATIO_FLOOR and info.file_size > MAX_RATIO * max(info.compress_size, 1):
                raise BadRequest(
                    f"the archive member {info.filename!r} claims a compression ratio of "
                    f"{info.file_size / max(info.compress_size, 1):.0f}:1 (over {MAX_RATIO}:1); refused as "
                    "a zip bomb"
                )
        if limit is not None and total > limit:
            raise VolumeTooLarge(
                f"the archive unpacks to {total} bytes, over the limit of {limit} bytes for a volume of at "
                f"most {max_bytes} bytes"
            )
        self.names = list(self._infos)

    def close(self) -> None:
        self._zip.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def size(self, name: str) -> int:
        return self._infos[name].file_size

    def read(self, name: str) -> bytes:
        try:
            return self._zip.read(self._infos[name])
        except (zipfile.BadZipFile, EOFError, OSError, NotImplementedError, RuntimeError) as exc:
            raise BadRequest(
                f"the archive member {name!r} could not be read (damaged or truncated?): {exc}"
            ) from None

    def find(self, wanted: str, beside: str) -> str | None:
        """The member a header names as its data file (`wanted`, relative to the header `beside`)."""
        folder = posixpath.dirname(beside)
        target = posixpath.normpath(posixpath.join(folder, wanted.replace("\\", "/")))
        if target in self._infos:
            return target
        base = posixpath.basename(target).lower()
        matches = [n for n in self.names if posixpath.basename(n).lower() == base]
        return matches[0] if len(matches) == 1 else None
