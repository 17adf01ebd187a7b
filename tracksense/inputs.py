"""What a user's input must be before it is read: a regular file (a FIFO nobody writes
would block the open forever, a folder or a device is no file), a plain ASCII number
(Python's float() also takes ``1_0`` and non-ASCII digits, which no CSV or shell user
means), text without control characters (a newline in a name breaks every line it is
printed on)."""

from __future__ import annotations

import os
import re
import stat
from pathlib import Path

__all__ = ["control_character", "plain_float", "plain_int", "regular_file"]

_KINDS = (
    (stat.S_ISDIR, "a folder"),
    (stat.S_ISFIFO, "a FIFO (named pipe)"),
    (stat.S_ISSOCK, "a socket"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
)
# ASCII decimal or scientific notation, or the words float() gives inf/nan for (refused as
# not finite by the callers, which say so)
_FLOAT = re.compile(r"[+-]?(?:(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?|inf|infinity|nan)")
_INT = re.compile(r"[+-]?[0-9]+")


def regular_file(path: str | Path, what: str, error: type[Exception]) -> Path:
    """``path`` if it is a regular file (symlinks followed), else ``error`` naming what it
    is: missing ("no such WHAT"), a folder, a FIFO, a socket, a device. Checked with stat,
    which never blocks, before any open."""
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        raise error(f"{path}: no such {what}") from None
    except OSError as err:
        raise error(f"{path}: cannot read the {what}: {err.strerror}") from None
    if not stat.S_ISREG(mode):
        kind = next((name for test, name in _KINDS if test(mode)), "not a regular file")
        raise error(f"{path}: {kind}, not a {what}")
    return Path(path)


def plain_float(text: str) -> float:
    """float(text) of plain ASCII notation (``12``, ``-0.5``, ``1e-3``; surrounding spaces
    allowed); ValueError for anything else (``1_0``, fullwidth or Arabic-Indic digits)."""
    if not text.isascii() or not _FLOAT.fullmatch(text.strip().lower()):
        raise ValueError(f"not a plain number: {text!r}")
    return float(text)


def plain_int(text: str) -> int:
    """int(text) of plain ASCII digits with an optional sign; ValueError otherwise."""
    if not text.isascii() or not _INT.fullmatch(text.strip()):
        raise ValueError(f"not a plain integer: {text!r}")
    return int(text)


def control_character(text: str) -> str | None:
    """The first control character of ``text`` (newline, NUL, tab, DEL, ...), shown as its
    escape (``'\\n'``), or None."""
    for ch in text:
        if ch < " " or "\x7f" <= ch <= "\x9f":
            return repr(ch)
    return None
