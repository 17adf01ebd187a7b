"""The ``tracksense`` command line.

Parsers are built here with no heavy import; each subcommand imports what it needs when it
runs, so ``tracksense inspect`` never pays for pgmpy or scikit-learn.
Exit codes: 0 success, 1 runtime failure (one line on stderr), 2 bad usage.
"""

from __future__ import annotations

import argparse
import importlib
import signal
import sys
import threading
import typing
from collections.abc import Callable, Sequence

from tracksense._version import __version__
from tracksense.errors import TracksenseError, UsageError
from tracksense.outputs import WRITE_ERRNOS, os_reason
from tracksense.pipeline.argtypes import (
    output_dir,
    output_file,
    positive_duration,
    positive_int,
    seed,
    workers,
)

__all__ = ["OneLineParser", "build_parser", "console_main", "main"]

EXIT_OK, EXIT_FAILURE, EXIT_USAGE = 0, 1, 2


def _handler(module: str, func: str) -> Callable[[argparse.Namespace], int]:
    """A subcommand handler imported only when that subcommand runs."""

    def run(args: argparse.Namespace) -> int:
        return int(getattr(importlib.import_module(f"tracksense.pipeline.{module}"), func)(args))

    return run


class OneLineParser(argparse.ArgumentParser):
    """An ArgumentParser whose usage errors are one line on stderr (exit 2), no usage block."""

    def error(self, message: str) -> typing.NoReturn:
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    # here, not at the module's top: its numpy import runs inside main's handlers
    from tracksense.pipeline.simulate.terrain import TERRAIN_NAMES

    parser = OneLineParser(
        prog="tracksense",
        description="Terrain classification for skid-steer vehicles from their own drivetrain.",
    )
    parser.add_argument("--version", action="version", version=f"tracksense {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    # simulate ------------------------------------------------------------------------
    p = sub.add_parser(
        "simulate",
        help="record simulated runs of the tracked vehicle",
        description="Simulate the tracked vehicle: CAN frames (default DBC) and Xbus IMU bytes "
        "go through the real decoders into an MCAP recording.",
    )
    p.add_argument("--config", default=None, help="vehicle TOML (default: the seed-002 vehicle)")
    p.add_argument("--terrain", choices=TERRAIN_NAMES, help="terrain of a single run")
    p.add_argument("--duration", type=positive_duration, default=60.0, help="seconds per run")
    p.add_argument("--seed", type=seed, default=1, help="random seed (same seed, same bytes)")
    p.add_argument(
        "--scenario",
        choices=("paper", "random"),
        default="paper",
        help="paper: the straight/turn/stop primitives of Galati & Reina 2019; "
        "random: drawn speeds, turn rates and durations (default: paper)",
    )
    p.add_argument("-o", "--output", type=output_file, help="output .mcap of a single run")
    p.add_argument("--campaign", action="store_true", help="labelled runs on every terrain")
    p.add_argument(
        "--runs-per-terrain",
        type=positive_int,
        default=10,
        help="runs of each terrain in a campaign (default: 10)",
    )
    p.add_argument("--out-dir", type=output_dir, help="output folder of a campaign")
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="replace the campaign runs already in --out-dir, or the file -o names "
        "(default: refuse to mix with or replace them)",
    )
    p.add_argument("--workers", type=workers, default=1, help="processes for a campaign")
    p.add_argument("--no-raw", action="store_true", help="do not store raw CAN/serial streams")
    p.add_argument("--quiet", action="store_true", help="no progress bar (campaign)")
    p.set_defaults(func=_handler("simulate.run", "run_simulate"))

    # inspect -------------------------------------------------------------------------
    p = sub.add_parser(
        "inspect",
        help="summarise a recording (channels, rates, gaps, errors)",
        description="Channels, schemas, message counts, duration, rates, gaps and decode errors "
        "of a recording. Exit 1 when the file is damaged or unfinished.",
    )
    p.add_argument("file", help="an MCAP recording")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.add_argument("--recover", action="store_true", help="write a finished copy (needs -o)")
    p.add_argument("-o", "--output", type=output_file, help="output of --recover")
    p.add_argument("--overwrite", action="store_true", help="replace an existing -o file")
    p.set_defaults(func=_handler("inspection", "run_inspect"))

    _add_later_commands(sub)
    return parser


def _add_later_commands(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Subcommands provided by modules that register themselves (see _COMMANDS)."""
    for module, adder in _COMMANDS:
        try:
            mod = importlib.import_module(f"tracksense.pipeline.{module}")
        except ModuleNotFoundError as err:
            if err.name == f"tracksense.pipeline.{module}":
                continue
            raise
        getattr(mod, adder)(sub)


# (module in tracksense.pipeline, function adding its subparser). These modules keep their
# top level free of heavy imports.
_COMMANDS: list[tuple[str, str]] = [
    ("import_csv", "add_import_csv_parser"),
    ("import_data", "add_import_parser"),
    ("extract", "add_extract_parser"),
    ("train", "add_train_parsers"),
    ("record", "add_record_parser"),
    ("live", "add_live_parsers"),
    ("export_bn", "add_export_bn_parser"),
    ("label", "add_label_parser"),
]


def _raise_interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


def _terminate_as_interrupt() -> dict[int, typing.Any]:
    """SIGTERM (and SIGHUP unless ignored, as under nohup) raise KeyboardInterrupt until a
    command installs its own stop handlers: one killed while it starts cleans up and says
    so as after Ctrl-C, instead of dying with a half-made output. Returns the handlers
    replaced (console_main puts them back)."""
    old: dict[int, typing.Any] = {}
    if threading.current_thread() is not threading.main_thread():
        return old  # Python installs handlers on the main thread only
    for name in ("SIGTERM", "SIGHUP"):
        sig = getattr(signal, name, None)
        if sig is not None and signal.getsignal(sig) is not signal.SIG_IGN:
            old[sig] = signal.signal(sig, _raise_interrupt)
    return old


def console_main() -> int:
    """The ``tracksense`` program: :func:`main` with SIGTERM/SIGHUP taken as Ctrl-C while
    a command starts. Only the program installs them: a library call leaves its caller's
    signal handlers alone."""
    previous = _terminate_as_interrupt()
    try:
        return main()
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def main(argv: Sequence[str] | None = None) -> int:
    command = "tracksense"
    args: argparse.Namespace | None = None
    try:
        args = build_parser().parse_args(argv)
        command = f"tracksense {args.command}"
        return int(args.func(args))
    except TracksenseError as err:
        print(f"{command}: error: {err}", file=sys.stderr)
        return EXIT_USAGE if isinstance(err, UsageError) else EXIT_FAILURE
    except KeyboardInterrupt:
        print(f"{command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return EXIT_OK
    except OSError as err:  # a write the disk or folder refused, wherever it was not caught
        if err.errno not in WRITE_ERRNOS:
            raise
        # a writer that names no file (an MCAP stream's flush): the output it was writing
        named = err.filename or getattr(args, "output", None)
        where = f"{named}: " if named else ""
        print(f"{command}: error: {where}{os_reason(err)}", file=sys.stderr)
        return EXIT_FAILURE


if __name__ == "__main__":
    sys.exit(console_main())
