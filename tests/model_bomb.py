"""A model file that lists an inflated member with its true digest: a decompression bomb.

Shared by the model-file tests, the CLI robustness suite and ``benchmarks/bench_hostile.py``.
"""

from __future__ import annotations

import hashlib
import json
import zipfile
from pathlib import Path

MEMBER = "arrays.npz"
_MIB = 1 << 20


def write_member_bomb(model: Path, out: Path, size: int) -> Path:
    """Copy ``model`` to ``out`` with ``arrays.npz`` replaced by ``size`` zero bytes (a whole
    number of MiB), deflated to almost nothing, and the manifest's digest made to match."""
    zero = bytes(_MIB)
    digest = hashlib.sha256()
    for _ in range(size // _MIB):
        digest.update(zero)
    with zipfile.ZipFile(model) as zf:
        members = {n: zf.read(n) for n in zf.namelist()}
    manifest = json.loads(members.pop("manifest.json"))
    manifest["members"][MEMBER] = digest.hexdigest()
    with zipfile.ZipFile(out, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("manifest.json", json.dumps(manifest))
        for name, data in members.items():
            if name != MEMBER:
                zf.writestr(name, data)
        with zf.open(MEMBER, "w", force_zip64=True) as member:
            for _ in range(size // _MIB):
                member.write(zero)
    return out
