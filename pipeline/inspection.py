"""``tracksense inspect``: what is in a recording, and recovery of unfinished ones."""

from __future__ import annotations

import argparse
import json

from tracksense.drivers.recording.chunks import records_problem, summary_problem
from tracksense.drivers.recording.recovery import (
    RecordingReport,
    inspect_recording,
    recover_recording,
)
from tracksense.drivers.recording.topics import DECODED_TOPICS
from tracksense.errors import ModelError, RecordingError, UsageError
from tracksense.pipeline.argtypes import check_output

__all__ = [
    "can_decode_errors",
    "data_duration_s",
    "format_report",
    "records_problem",
    "run_inspect",
]


def can_decode_errors(report: RecordingReport) -> int:
    """Frames of the DBC's motor messages that did not decode when the recording was made
    (an imported CAN log's ``can_decode_errors``); 0 when none were counted."""
    text = str(report.metadata.get("tracksense", {}).get("can_decode_errors", "0"))
    return int(text) if text.isdigit() else 0


def data_duration_s(report: RecordingReport) -> float:
    """The recording's duration as ``label`` and ``read_recording`` take it: its first IMU
    or motor sample to the latest of their last samples plus one mean sample period
    (:mod:`tracksense.drivers.recording.segments`); the span of all records without them."""
    from tracksense.drivers.recording.segments import stream_end_s

    decoded = [s for s in report.streams if s.topic in DECODED_TOPICS and s.samples]
    if not decoded:
        return report.duration_s
    end = max(stream_end_s(s.first_s, s.last_s, s.samples) for s in decoded)
    return end - min(s.first_s for s in decoded)


def format_report(report: RecordingReport) -> str:
    meta = report.metadata.get("tracksense", {})
    lines = [
        f"file       {report.path}",
        f"state      {report.state}" + (f" ({report.error})" if report.error else ""),
        f"duration   {report.duration_s:.3f} s   chunks {report.chunks}   "
        f"library {report.library or '?'}",
    ]
    keys = ("vehicle", "label", "run_id", "split_index", "dbc_name", "dbc_digest")
    for key in (*keys, "tracksense_version", "source"):
        if key in meta:
            lines.append(f"{key:<10} {meta[key]}")
    lines.append("")
    lines.append(
        f"{'topic':<26}{'schema':<30}{'msgs':>7}{'samples':>10}{'rate Hz':>10}"
        f"{'gaps':>6}{'max gap s':>11}{'dropped':>9}{'back':>6}{'max back s':>12}"
    )
    for s in report.streams:
        lines.append(
            f"{s.topic:<26}{s.schema:<30}{s.messages:>7}{s.samples:>10}{s.rate_hz:>10.2f}"
            f"{s.gaps:>6}{s.longest_gap_s:>11.3f}{s.dropped:>9}{s.backwards:>6}"
            f"{s.longest_back_s:>12.3f}"
        )
    if report.decode_errors:
        lines.append(f"decode errors: {report.decode_errors}")
    can_errors = can_decode_errors(report)
    if can_errors:
        lines.append(
            f"CAN decode errors: {can_errors} frames of the DBC's motor messages undecodable "
            "at import (left out)"
        )
    for d in report.damaged:
        lines.append(f"damaged    chunk {d.number} ({d.start_s:.3f}-{d.end_s:.3f} s): {d.reason}")
    lines += [f"note       {note}" for note in report.notes]
    backs = [s for s in report.streams if s.backwards]
    for s in backs:
        if s.topic not in DECODED_TOPICS:  # raw frames: as the log stamped them
            lines.append(
                f"time back  {s.topic}: {s.backwards} steps, longest "
                f"{s.longest_back_s * 1e3:.3f} ms (a logger's timestamp jitter: the frames "
                "are kept in the order they decode in, each controller cycle whole)"
            )
            continue
        lines.append(
            f"time back  {s.topic}: {s.backwards} steps, longest {s.longest_back_s:.3f} s "
            + ("(each a repeated time; " if s.longest_back_s == 0 else "(")
            + "the reader drops the samples not later than what came before)"
        )
    return "\n".join(lines)


def run_inspect(args: argparse.Namespace) -> int:
    from tracksense.drivers.recording.sniff import refuse_foreign
    from tracksense.pipeline.model_inspection import format_model, is_model_file, model_summary

    if is_model_file(args.file):  # a .tsm: what it holds, from its checked manifest
        from tracksense.classifiers.persistence import ModelFile

        if args.recover or args.output:
            raise UsageError(f"{args.file}: a model file: --recover and -o are for recordings")
        model = ModelFile.open(args.file)  # members size-capped and checked against digests
        try:
            summary = model_summary(model.manifest, model.state)
            text = json.dumps(summary, indent=2) if args.json else format_model(args.file, summary)
        except (TypeError, ValueError, AttributeError, KeyError) as err:  # a hand-edited field
            raise ModelError(f"{args.file}: a manifest field of the wrong kind: {err}") from err
        print(text)
        return 0
    refuse_foreign(args.file)  # a bag, a CAN log, a table: say what it is and what reads it
    if args.recover:
        if not args.output:
            raise UsageError("--recover needs -o FIXED.mcap")
        check_output(args.output, [args.file], overwrite=args.overwrite)
        report = recover_recording(args.file, args.output)
        report.duration_s = data_duration_s(report)
        print(f"recovered {report.duration_s:.3f} s in {report.chunks} chunks -> {args.output}")
        return 0
    if args.output:
        raise UsageError("-o is the output of --recover; without --recover it means nothing")
    report = inspect_recording(args.file)
    report.duration_s = data_duration_s(report)  # the one definition, not the records' span
    if args.json:
        print(
            json.dumps(
                {**report.to_dict(), "can_decode_errors": can_decode_errors(report)}, indent=2
            )
        )
    else:
        print(format_report(report))
    if not report.finished:
        problem = report.error or "no summary (the recorder was stopped before it finished)"
        raise RecordingError(
            f"{args.file}: unfinished recording: {problem}; {report.chunks} complete chunks "
            "readable; 'tracksense inspect --recover FILE -o FIXED.mcap' writes a finished copy"
        )
    problem = summary_problem(args.file)
    if problem:  # extract and replay walk the data section instead (with a warning)
        raise RecordingError(
            f"{args.file}: damaged: {problem}; readers walk the data section instead of its "
            "index; 'tracksense inspect --recover FILE -o FIXED.mcap' writes a copy with a "
            "new summary"
        )
    problem = records_problem(args.file)
    if problem:  # the footer's summary is of a file this one is not
        raise RecordingError(
            f"{args.file}: damaged: {problem}; the summary above is not of the data the file "
            "holds, and readers see only what it lists; 'tracksense inspect --recover FILE -o "
            "FIXED.mcap' writes a copy of every chunk that can still be read"
        )
    if report.damaged:
        raise RecordingError(
            f"{args.file}: {report.state}; readers skip them (a gap each); "
            "'tracksense inspect --recover FILE -o FIXED.mcap' writes a copy of the intact ones"
        )
    if report.schema_mismatches:  # extract and replay refuse such a file: say it here too
        raise RecordingError(f"{args.file}: {report.schema_mismatches[0]}")
    backs = [s.topic for s in report.streams if s.backwards and s.topic in DECODED_TOPICS]
    if backs:
        raise RecordingError(
            f"{args.file}: time goes backwards in {', '.join(backs)}; readers drop the samples "
            "not later than what came before"
        )
    return 0
