"""``tracksense label``: terrain segments from a CSV onto a copy of a recording.

The original is kept: the labelled copy goes to ``-o`` (default ``FILE.labelled.mcap`` next
to it), with the segments as ``/terrain/label`` messages (see
:mod:`tracksense.drivers.recording.segments`). Everything is checked before the copy: the
CSV, the output path, that the input is an intact finished recording and that no segment
ends after its data.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from tracksense.errors import TracksenseError
from tracksense.pipeline.argtypes import check_output, output_file

__all__ = ["add_label_parser", "default_output", "run_label"]


def default_output(path: str | Path) -> Path:
    """``run.mcap`` -> ``run.labelled.mcap``, beside it."""
    p = Path(path)
    return p.with_name(f"{p.stem if p.suffix == '.mcap' else p.name}.labelled.mcap")


def add_label_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "label",
        help="write terrain segments (t_start,t_end,label CSV) onto a copy of a recording",
        description="Write a copy of a recording whose terrain labels are the segments of a "
        "CSV (t_start,t_end,label in seconds from the recording start; time no segment "
        "covers is unlabelled). The original is not changed.",
    )
    p.add_argument("file", help="a tracksense recording (.mcap)")
    p.add_argument(
        "--segments",
        required=True,
        help="CSV with a header t_start,t_end,label: sorted, non-overlapping rows [s]",
    )
    p.add_argument(
        "-o",
        "--output",
        type=output_file,
        help="labelled copy (default: FILE.labelled.mcap next to FILE; never FILE itself)",
    )
    p.add_argument("--overwrite", action="store_true", help="replace an existing -o file")
    p.add_argument("--quiet", action="store_true", help="print nothing on success")
    p.set_defaults(func=run_label)


def run_label(args: argparse.Namespace) -> int:
    from tracksense.drivers.recording.segments import (
        label_recording,
        read_segments,
        recording_span,
    )

    segments = read_segments(args.segments)
    src = Path(args.file)
    out = Path(args.output) if args.output else default_output(src)
    if not args.output:
        try:
            output_file(str(out))
        except argparse.ArgumentTypeError as err:
            raise TracksenseError(str(err)) from err
    if out.exists() and not out.is_file():  # renamed onto, a device would be replaced
        raise TracksenseError(f"{out}: not a regular file; label writes the copy as a file")
    # the recording and the CSV alike: a usage error (exit 2), even with --overwrite
    check_output(out, [src, args.segments], overwrite=args.overwrite, default=not args.output)
    span = recording_span(src)
    done = label_recording(src, segments, out, segments_file=args.segments, span=span)
    if not args.quiet:
        labels = len({s.label for s in segments})
        print(
            f"{src} -> {done.path}: {done.segments} segments ({labels} labels, {done.gaps} "
            f"unlabelled gaps) over {done.duration_s:.1f} s; {done.replaced} label messages "
            "of the input replaced"
        )
    return 0
