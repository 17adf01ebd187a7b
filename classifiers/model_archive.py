"""The zip container of a ``.tsm`` model file, read without trusting its headers.

Every member's declared size is checked against a cap before it is inflated, and inflation
stops at the cap whatever the header claimed; an NPZ member's arrays are size-checked
before numpy allocates them. Loading uses ``allow_pickle=False`` throughout.
"""

from __future__ import annotations

import io
import math
import zipfile
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from tracksense.classifiers.manifest import MAX_MEMBERS
from tracksense.errors import ModelError
from tracksense.inputs import regular_file

__all__ = [
    "MANIFEST",
    "MAX_MANIFEST_BYTES",
    "MAX_MEMBER_BYTES",
    "CappedZipFile",
    "load_npz",
    "open_archive",
]

# Size caps, checked before inflating anything: 256 MiB is 33 million float64 values, far
# beyond the few MB of fitted arrays of any model trained here; a manifest is a few kB.
MAX_MEMBER_BYTES = 256 << 20
MAX_MANIFEST_BYTES = 1 << 20
MANIFEST = "manifest.json"
_CHUNK = 1 << 20


class CappedZipFile(zipfile.ZipFile):
    """A zip archive whose members are size-checked before they are inflated.

    ``read`` refuses a member whose declared size exceeds the cap, then inflates it in
    chunks and stops at the cap whatever the header claimed: a 1 MB file listing a 1 GiB
    member costs 1 MB of reading, not 1 GiB of memory.
    """

    def __init__(self, file: str | Path, cap: int | None = None) -> None:
        super().__init__(file)
        self.cap = MAX_MEMBER_BYTES if cap is None else cap
        self.where = str(file)
        if len(self.infolist()) > MAX_MEMBERS:
            raise ModelError(
                f"{file}: {len(self.infolist())} members, a model file has at most {MAX_MEMBERS}"
            )

    def read(self, name: Any, pwd: bytes | None = None) -> bytes:
        cap = MAX_MANIFEST_BYTES if name == MANIFEST else self.cap
        info = self.getinfo(name)  # KeyError when absent, as zipfile does
        if info.file_size > cap:
            raise ModelError(
                f"{self.where}: member {name} declares {info.file_size} bytes "
                f"(a model member has at most {cap})"
            )
        parts, size = [], 0
        try:
            with self.open(info, pwd=pwd) as member:
                while chunk := member.read(min(_CHUNK, cap + 1 - size)):
                    parts.append(chunk)
                    size += len(chunk)
                    if size > cap:
                        raise ModelError(f"{self.where}: member {name} inflates beyond {cap} bytes")
        except (zlib.error, zipfile.BadZipFile, EOFError, OSError, NotImplementedError) as err:
            # a damaged deflate stream, a bad CRC, a cut file, an unknown compression
            raise ModelError(f"{self.where}: member {name} is unreadable: {err}") from err
        return b"".join(parts)


def open_archive(path: str | Path) -> CappedZipFile:
    """A model file as a size-capped zip archive (ModelError, one line, when it is not one)."""
    path = regular_file(path, "model file", ModelError)  # a FIFO or folder named, no hang
    if not zipfile.is_zipfile(path):
        raise ModelError(f"{path}: not a tracksense model file (not a zip archive)")
    try:
        return CappedZipFile(path)
    except (zipfile.BadZipFile, OSError, ValueError, EOFError) as err:
        raise ModelError(f"{path}: not a tracksense model file: {err}") from err


def load_npz(blob: bytes, cap: int | None = None) -> dict[str, np.ndarray]:
    """The arrays of an ``.npz`` blob, without pickle, each entry size-checked first.

    An npz is itself a zip: an entry whose declared size exceeds ``cap``, or whose array
    header asks for more than the entry holds, is refused before numpy allocates it.

    Raises
    ------
    ValueError
        Over the cap, or not an npz of plain arrays (also zipfile.BadZipFile, OSError).
    """
    cap = MAX_MEMBER_BYTES if cap is None else cap
    with zipfile.ZipFile(io.BytesIO(blob)) as inner:
        if len(inner.infolist()) > MAX_MEMBERS * 16 or any(
            i.file_size > cap for i in inner.infolist()
        ):
            raise ValueError(f"an array entry is larger than {cap} bytes")
        sizes = {i.filename.removesuffix(".npy"): i.file_size for i in inner.infolist()}
    out: dict[str, np.ndarray] = {}
    with np.load(io.BytesIO(blob), allow_pickle=False) as npz:
        for key in npz.files:
            with npz.zip.open(f"{key}.npy") as f:
                version = np.lib.format.read_magic(f)
                read_header = (
                    np.lib.format.read_array_header_1_0
                    if version == (1, 0)
                    else np.lib.format.read_array_header_2_0
                )
                shape, _, dtype = read_header(f)
            need = math.prod(shape) * dtype.itemsize
            if need > sizes.get(key, 0):
                raise ValueError(f"array {key!r} claims {need} bytes, its entry holds less")
            out[key] = npz[key]
    return out
