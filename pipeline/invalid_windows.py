"""One line on stderr when no window of a recording is valid (extract, replay): a stream
missing from the recording (only IMU, or empty blocks of one stream), a NaN sample in every
window, implausible values. ``19 windows (0 valid)`` alone said nothing of why.

A stream missing from the whole recording is an error (exit 1: no window of it can ever be
valid); any other reason is a warning (the table or the decisions are still the data's).
"""

from __future__ import annotations

import re
from collections import Counter
from collections.abc import Sequence

__all__ = ["STREAMS", "no_valid_note"]

STREAMS = ("imu", "motors")
_ARGS = re.compile(r"\(.*\)$")  # too_few_samples(3) -> too_few_samples


def no_valid_note(valid: Sequence[bool], reasons: Sequence[str]) -> tuple[str, bool] | None:
    """None when some window is valid (or there is none); else the line saying why none is
    (``0 of 19 windows valid: ...``) and whether a stream is missing (an error)."""
    n = len(valid)
    if n == 0 or any(bool(v) for v in valid):
        return None
    parts = [set(str(r).split(";")) - {""} for r in reasons]
    missing = [s for s in STREAMS if all(f"{s}:too_few_samples(0)" in p for p in parts)]
    if missing:
        names = " and ".join(f"/{s}" for s in missing)
        return f"0 of {n} windows valid: the recording holds no {names} sample", True
    counts = Counter(_ARGS.sub("", kind) for p in parts for kind in p)
    top = ", ".join(f"{kind} in {count}" for kind, count in counts.most_common(3))
    return f"0 of {n} windows valid: {top or 'no reason recorded'}", False
