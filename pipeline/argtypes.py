"""argparse value types shared by the subcommands (bad values exit 2 with one line).

Every number a user types is checked here, before any work: finite, in range. Output
paths are checked writable here too, so a typo in ``-o`` costs nothing (not a fit of
35 s followed by a traceback).
"""

from __future__ import annotations

import argparse
import math
import os
from collections.abc import Sequence
from pathlib import Path
from urllib.parse import urlsplit

__all__ = [
    "MAX_DURATION_S",
    "MAX_SEED",
    "check_output",
    "check_report_inputs",
    "class_label",
    "folder_writable",
    "folds",
    "input_file",
    "output_dir",
    "output_file",
    "persistence",
    "playback_speed",
    "positive_duration",
    "positive_float",
    "positive_int",
    "same_path",
    "scheduler_address",
    "seed",
    "split_duration",
    "window_length",
    "workers",
]

# A week of data in one run: beyond it a float second loses sub-microsecond resolution
# only slowly, but no vehicle run or wait is that long; 1e12 s is a typo, not a request.
MAX_DURATION_S = 7 * 86400.0
# The shortest window or hop the command line takes [s]: 4 samples of a 400 Hz IMU. No
# terrain signature is shorter, and an hour of data then already makes 360 000 windows
# (the vehicle file bounds its own windows by its sample rates).
MIN_WINDOW_S = 0.01
# Playback faster than this no virtual bus or pty carries (400 kHz of IMU frames).
MAX_SPEED = 1000.0
# Slow motion beyond this stretches one 10 s window over 17 min of wall time: a typo, not a
# pace anyone watches (a --speed 1e-9 replay would run for centuries).
MIN_SPEED = 0.01
# numpy's SeedSequence takes any non-negative int; 32 bits keep seeds printable and portable.
MAX_SEED = 2**32 - 1
# More processes than this many per core only add memory, never speed.
WORKERS_PER_CORE = 4
# Address schemes dask.distributed speaks (distributed.comm registry).
_SCHEDULER_SCHEMES = ("tcp", "tls", "inproc", "ucx", "ws", "wss")


def _number(text: str) -> float:
    from tracksense.inputs import plain_float

    try:
        value = plain_float(text)  # ASCII notation: not float()'s 2_0 (20) or fullwidth digits
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number: {text!r}")
    return value


def _integer(text: str) -> int:
    from tracksense.inputs import plain_int

    try:
        return plain_int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None


def positive_float(text: str) -> float:
    """A finite number > 0."""
    value = _number(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be > 0: {text!r}")
    return value


def positive_duration(text: str) -> float:
    """A duration [s]: finite, > 0 and at most :data:`MAX_DURATION_S` (a week)."""
    value = positive_float(text)
    if value > MAX_DURATION_S:
        raise argparse.ArgumentTypeError(f"must be at most {MAX_DURATION_S:g} s (a week): {text!r}")
    return value


def window_length(text: str) -> float:
    """A window length or hop [s]: from :data:`MIN_WINDOW_S` (10 ms) to a week."""
    value = positive_duration(text)
    if value < MIN_WINDOW_S:
        raise argparse.ArgumentTypeError(f"must be at least {MIN_WINDOW_S:g} s: {text!r}")
    return value


def split_duration(text: str) -> float:
    """``record --split-duration`` [s]: at least one recorder flush and two stored blocks
    (a shorter file holds less than one block of each stream: thousands of files, no window)."""
    from tracksense.drivers.recorder import BLOCK_S, FLUSH_INTERVAL_S

    value = positive_duration(text)
    shortest = max(FLUSH_INTERVAL_S, 2 * BLOCK_S)
    if value < shortest:
        raise argparse.ArgumentTypeError(
            f"must be at least {shortest:g} s (the recorder flushes every "
            f"{FLUSH_INTERVAL_S:g} s, stores blocks of {BLOCK_S:g} s): {text!r}"
        )
    return value


def class_label(text: str) -> str:
    """A terrain label (``--label``): not blank, not the answer ``unknown``."""
    from tracksense.class_labels import label_problem

    problem = label_problem(text)
    if problem is not None:
        raise argparse.ArgumentTypeError(f"{text!r} {problem}")
    return text.strip()


def playback_speed(text: str) -> float:
    """A playback speed: from :data:`MIN_SPEED` to :data:`MAX_SPEED` times real time."""
    value = positive_float(text)
    if value < MIN_SPEED:
        raise argparse.ArgumentTypeError(f"must be at least {MIN_SPEED:g}: {text!r}")
    if value > MAX_SPEED:
        raise argparse.ArgumentTypeError(f"must be at most {MAX_SPEED:g}: {text!r}")
    return value


def positive_int(text: str) -> int:
    """An integer >= 1."""
    value = _integer(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1: {text!r}")
    return value


def seed(text: str) -> int:
    """A random seed: an integer in [0, 2**32 - 1]."""
    value = _integer(text)
    if not 0 <= value <= MAX_SEED:
        raise argparse.ArgumentTypeError(f"must be in [0, {MAX_SEED}]: {text!r}")
    return value


def folds(text: str) -> int:
    """A number of cross-validation folds: an integer >= 2 (the table bounds it from above)."""
    value = _integer(text)
    if value < 2:
        raise argparse.ArgumentTypeError(f"must be >= 2: {text!r}")
    return value


def workers(text: str) -> int:
    """A number of worker processes: 1 to :data:`WORKERS_PER_CORE` per core of this machine."""
    value = positive_int(text)
    limit = WORKERS_PER_CORE * (os.cpu_count() or 1)
    if value > limit:
        raise argparse.ArgumentTypeError(
            f"must be at most {limit} ({WORKERS_PER_CORE} per core of this machine): {text!r}"
        )
    return value


def persistence(text: str) -> float:
    """A probability in (0, 1) (a terrain-persistence prior: 1 would hold the first terrain
    forever, whatever the windows say)."""
    value = positive_float(text)
    if value >= 1:
        raise argparse.ArgumentTypeError(
            f"must be in (0, 1): {text!r} (1 never lets the terrain change)"
        )
    return value


def scheduler_address(text: str) -> str:
    """A dask.distributed scheduler address: ``SCHEME://HOST:PORT`` or ``HOST:PORT``."""
    full = text if "://" in text else f"tcp://{text}"
    try:
        parts = urlsplit(full)
        port = parts.port
    except ValueError:
        port, parts = None, None
    if parts is None or parts.scheme not in _SCHEDULER_SCHEMES or not parts.hostname:
        raise argparse.ArgumentTypeError(
            f"not a scheduler address (expected tcp://HOST:PORT): {text!r}"
        )
    if parts.scheme != "inproc" and port is None:
        raise argparse.ArgumentTypeError(f"scheduler address needs a port (HOST:PORT): {text!r}")
    return text


def folder_writable(folder: Path) -> bool:
    """True when a file can be created in ``folder``: tried, not asked of ``os.access``,
    which says yes to root for read-only mounts and pseudo file systems (/proc, /sys)."""
    import tempfile

    try:
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".tracksense-probe-"):
            return True
    except OSError:
        return False


def _file_writable(path: Path) -> bool:
    # opened for appending and closed unwritten: the file's bytes and mtime stay
    if not os.access(path, os.W_OK):
        return False
    try:
        with open(path, "ab"):
            return True
    except OSError:
        return False


def _existing_ancestor(path: Path) -> Path:
    for parent in (path, *path.parents):
        if parent.exists():
            return parent
    return Path(".")


def output_file(text: str) -> str:
    """An output file whose folder exists and is writable (the file itself may exist)."""
    if not text:
        raise argparse.ArgumentTypeError("empty output path")
    path = Path(text)
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{text}: is a folder, expected a file name")
    folder = path.parent
    if not folder.exists():
        blocker = _existing_ancestor(folder)
        if blocker.exists() and not blocker.is_dir():
            raise argparse.ArgumentTypeError(f"{text}: {blocker} is a file, not a folder")
        raise argparse.ArgumentTypeError(f"{text}: folder {folder} does not exist")
    if not folder.is_dir():
        raise argparse.ArgumentTypeError(f"{text}: {folder} is a file, not a folder")
    if not folder_writable(folder):
        raise argparse.ArgumentTypeError(f"{text}: folder {folder} is not writable")
    if path.is_fifo() or path.is_socket():  # never opened: a FIFO would block
        raise argparse.ArgumentTypeError(f"{text}: {_kind_of(path)}, not a file")
    # a device is written in place by live (-o /dev/null); commands that rename onto -o
    # refuse it in check_output
    if path.is_file() and not _file_writable(path):
        raise argparse.ArgumentTypeError(f"{text}: file is not writable")
    return text


def output_dir(text: str) -> str:
    """An output folder: an existing writable folder, or one that can be created."""
    if not text:
        raise argparse.ArgumentTypeError("empty output path")
    path = Path(text)
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(f"{text}: is a file, expected a folder")
    base = _existing_ancestor(path)
    if not base.is_dir():
        raise argparse.ArgumentTypeError(f"{text}: {base} is a file, not a folder")
    if not folder_writable(base):
        raise argparse.ArgumentTypeError(f"{text}: folder {base} is not writable")
    return text


def same_path(a: str | Path, b: str | Path) -> bool:
    """True when ``a`` and ``b`` name one file: the same inode when both exist (a hard link,
    a symlink, ``./x`` and ``x``), else the same resolved path."""
    try:
        return os.path.samefile(a, b)
    except OSError:
        return Path(a).resolve() == Path(b).resolve()


def check_output(
    output: str | Path,
    inputs: Sequence[str | Path | None] = (),
    *,
    overwrite: bool = False,
    default: bool = False,
) -> None:
    """Refuse (UsageError, before the work) an output that is one of ``inputs`` (never
    allowed) or an existing file without ``overwrite`` (a field run is not replaced by a typo).
    ``default``: the user gave no -o, so the messages name ``output`` as the default output."""
    from tracksense.errors import UsageError

    name = f"{output} (the default output)" if default else f"-o {output}"
    for source in inputs:
        if source is not None and same_path(output, source):
            raise UsageError(f"{name}: the output is the input {source}; write a new file")
    if os.path.exists(output) and not os.path.isfile(output):
        # every output is written whole beside its name and renamed onto it: a device, a
        # FIFO or a folder there would be replaced (or the rename fail after the work)
        raise UsageError(f"{name}: {_kind_of(output)}, not a file; -o a file")
    if os.path.lexists(output) and not overwrite:
        if default:
            raise UsageError(f"{name} exists: --overwrite, or -o another file")
        raise UsageError(
            f"-o {output}: the file exists; choose a new name, or --overwrite to replace it"
        )


def _kind_of(path: str | Path) -> str:
    """What a non-regular path is, for a message."""
    import stat

    mode = os.stat(path).st_mode
    for test, kind in (
        (stat.S_ISDIR, "a folder"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
        (stat.S_ISFIFO, "a FIFO"),
        (stat.S_ISSOCK, "a socket"),
    ):
        if test(mode):
            return kind
    return "not a regular file"


def input_file(path: str | Path, what: str = "file", error: type[Exception] | None = None) -> Path:
    """``path`` as a regular file to read, or TracksenseError naming what it is instead
    (missing, a folder, a FIFO, a device): checked with stat, before any open that could
    block on a pipe nobody writes."""
    from tracksense.errors import TracksenseError
    from tracksense.inputs import regular_file

    return regular_file(path, what, error or TracksenseError)


def check_report_inputs(
    folder: str | Path,
    inputs: Sequence[str | Path | None],
    names: Sequence[str],
    suffixes: Sequence[str] = (),
) -> None:
    """Refuse (UsageError, before the work) a report folder where the report would write
    over one of ``inputs``: a file it writes by name (``names``) or by suffix (``suffixes``,
    anywhere under the folder)."""
    from tracksense.errors import UsageError

    root = Path(folder).resolve()
    for source in inputs:
        if source is None or not os.path.exists(source):
            continue
        hit = next((n for n in names if same_path(root / n, source)), None)
        real = Path(source).resolve()
        if hit is None and real.suffix.lower() in suffixes and real.is_relative_to(root):
            hit = str(real.relative_to(root))
        if hit is not None:
            raise UsageError(
                f"--report {folder}: the report writes {hit} there, which is the input "
                f"{source}; choose another folder"
            )
