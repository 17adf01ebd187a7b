"""What a file is, from its first bytes (and suffix), and which tracksense command reads it.

``tracksense import`` picks its reader with :func:`source_format`; the readers of
recordings (``extract``, ``inspect``) refuse what is not a recording in one line that says
what the file is and what would read it (:func:`foreign_file_message`).
"""

from __future__ import annotations

from pathlib import Path

__all__ = [
    "FORMATS",
    "MCAP_MAGIC",
    "file_head",
    "foreign_file_message",
    "refuse_foreign",
    "source_format",
]

FORMATS = ("ros2", "ros1", "canlog", "csv")
MCAP_MAGIC = b"\x89MCAP0\r\n"
_OTHER_MAGIC = {
    b"PAR1": "a Parquet table (a feature table? `tracksense train` / `evaluate` read it)",
    b"PK\x03\x04": "a zip archive (a tracksense model file? `tracksense live` / `replay` read it)",
    b"\x1f\x8b": "a gzip-compressed file (decompress it first)",
}


def file_head(path: Path, n: int = 16) -> bytes:
    """The first ``n`` bytes of a file (empty when it cannot be read)."""
    try:
        with open(path, "rb") as f:
            return f.read(n)
    except OSError:
        return b""


def _is_csv_dataset(path: Path) -> bool:
    """A folder of class folders holding CSV files (the layouts' data sets)."""
    return any(any(sub.glob("*.csv")) for sub in path.iterdir() if sub.is_dir())


def source_format(path: str | Path) -> tuple[str, str] | None:
    """(format, description) of an import source: ``ros2``, ``ros1``, ``canlog``, ``csv``."""
    from tracksense.drivers.recording.bags import bag_kind
    from tracksense.drivers.recording.canlog import can_log_kind

    p = Path(path)
    if not (p.is_file() or p.is_dir()):  # absent, or a FIFO / device: opening would block
        return None
    kind = bag_kind(p)
    if kind is not None and (kind != "ROS 2 sqlite3 bag" or p.suffix == ".db3"):
        return ("ros1" if kind.startswith("ROS 1") else "ros2"), kind
    if p.is_dir():
        return ("csv", "a folder of CSV class folders") if _is_csv_dataset(p) else None
    can_kind = can_log_kind(p)
    if can_kind is not None:
        return "canlog", can_kind
    return None


def foreign_file_message(path: str | Path) -> str | None:
    """One line for a file that is no recording but something tracksense reads otherwise
    (a ROS 2 sqlite3 or ROS 1 bag, a CAN log, a CSV data set, a feature table, ...);
    None for an MCAP file (a recording or a ROS 2 MCAP bag, read in place) or an unknown one.
    """
    p = Path(path)
    if p.is_file() and file_head(p, 8) == MCAP_MAGIC:
        return None
    found = source_format(p)
    if found is not None:
        fmt, kind = found
        if fmt == "csv":
            return (
                f"{p}: this is {kind}; run `tracksense import {p} --format csv --layout L "
                "-o OUTDIR`"
            )
        extra = " --imu IMU_SOURCE" if fmt == "canlog" else ""
        article = "an" if kind[0] in "AEIOU" else "a"
        return f"{p}: this is {article} {kind}; run `tracksense import {p}{extra} -o OUT.mcap`"
    if p.is_file():
        head = file_head(p)
        for magic, what in _OTHER_MAGIC.items():
            if head.startswith(magic):
                return f"{p}: this is {what}, not a recording"
        if p.suffix.lower() == ".csv":
            return (
                f"{p}: this is a CSV file, not a recording; `tracksense import DIR --format csv "
                "--layout L` reads CSV data sets (a folder of class folders)"
            )
    return None


def refuse_foreign(path: str | Path) -> None:
    """Raise the one-line :func:`foreign_file_message` for a file that is no recording."""
    from tracksense.errors import RecordingError

    message = foreign_file_message(path)
    if message is not None:
        raise RecordingError(message)
