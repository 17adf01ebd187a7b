"""``live`` and ``record`` sessions as the operator runs them (QA op report findings 1, 2, 5,
6, 13): one session at a time on an output file, the end of a ``--sim`` schedule is no
sensor fault at any speed, the simulator's options refused without ``--sim``, ``--duration``
in data seconds, and the schedule's ground truth recorded as labels. Real components: the
simulator on a python-can virtual bus and a pty, MCAP files read back."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys

import pytest

WIN = ["--window", "1", "--hop", "1"]  # the corpus model's windows


def _cli(argv: list[str], capsys) -> tuple[int, list[str], list[str]]:
    from tracksense.pipeline.cli import main

    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out.splitlines(), err.strip().splitlines()


def _started(argv: list[str]) -> tuple[subprocess.Popen, str]:
    """A CLI session in a child process, once it printed its first decision (it has
    started: its file has taken its name)."""
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "tracksense.pipeline.cli", *map(str, argv)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    return proc, proc.stdout.readline()


# -- finding 1: one session at a time on a file ---------------------------------------------
def test_a_second_session_on_the_same_output_is_refused_and_the_first_keeps_its_file(
    corpus, tmp_path, capsys
):
    from tracksense.drivers.recording.reader import read_recording

    out = tmp_path / "same.mcap"
    first = ["live", "--sim", "asphalt:120", "--model", corpus["model"], *WIN, "-o", out]
    proc, line = _started([*first, "--speed", "1"])
    try:
        assert line.startswith("{"), proc.stderr.read()
        for second in (
            ["live", "--sim", "sand:20", "--model", corpus["model"], *WIN, "-o", out],
            ["record", "--sim", "sand", "--duration", "2", "--overwrite", "-o", out],
        ):
            code, lines, err = _cli(second, capsys)
            # refused before the work: one line naming the session's file, nothing printed
            assert code == 2 and lines == [] and len(err) == 1, err
            assert "another live or record session is writing it" in err[0]
            assert str(out) in err[0] and "Traceback" not in err[0]
    finally:
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 0, stderr
    decisions = [line, *stdout.splitlines()]
    rec = read_recording(out)  # the first session's recording, whole
    assert rec.finished and len(rec.classifications) == len(decisions)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["same.mcap"]  # no partial left


def test_a_partial_held_by_a_starting_session_refuses_the_second(corpus, tmp_path, capsys):
    """The first session is still starting (its partial locked, not yet renamed): the
    second one names that partial, and leaves it and the older file alone."""
    from tracksense.pipeline.output_lock import OutputLock

    out = tmp_path / "run.mcap"
    out.write_bytes(b"an older recording")
    lock = OutputLock(out)
    try:
        argv = ["live", "--sim", "sand:20", "--model", corpus["model"], *WIN, "-o", out]
        code, _lines, err = _cli(argv, capsys)
        assert code == 2 and len(err) == 1 and ".run.mcap.partial" in err[0], err
        assert lock.partial.exists() and out.read_bytes() == b"an older recording"
    finally:
        lock.release(remove=True)
    # the lock gone (its session ended, or was killed): the next session runs
    code, lines, err = _cli([*argv, "--speed", "16"], capsys)
    assert code == 0 and lines, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.mcap"]


def test_inspect_calls_a_file_written_over_by_a_second_session_damaged(tmp_path, vehicle):
    """What two writers on one path left (QA: the second session truncated the first's
    file and wrote its whole, empty, recording over its start): the footer and summary
    at the end are of neither file's data. Exit 1, one line; an intact file is exit 0."""
    from tracksense.drivers.logger import open_recording
    from tracksense.pipeline.cli import main
    from tracksense.pipeline.simulate.run import simulate_recording

    a = simulate_recording(vehicle, "sand", 4.0, tmp_path / "a.mcap", seed=2)
    open_recording(str(tmp_path / "b.mcap"), vehicle, metadata={"source": "live"}).close()
    first, second = a.read_bytes(), (tmp_path / "b.mcap").read_bytes()
    both = tmp_path / "both.mcap"
    both.write_bytes(second + first[len(second) :])
    assert main(["inspect", str(a)]) == 0
    proc = subprocess.run(
        [sys.executable, "-m", "tracksense.pipeline.cli", "inspect", str(both)],
        capture_output=True,
        text=True,
    )
    err = proc.stderr.strip().splitlines()
    assert proc.returncode == 1 and len(err) == 1 and "Traceback" not in proc.stderr
    assert "damaged" in err[0] and f"ends at byte {len(second)}" in err[0]
    # extract says the same of it, not "0 windows" of a short recording
    proc = subprocess.run(
        [sys.executable, "-m", "tracksense.pipeline.cli", "extract", str(both), "-o",
         str(tmp_path / "t.parquet")],
        capture_output=True,
        text=True,
    )  # fmt: skip
    assert proc.returncode == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert f"ends at byte {len(second)}" in proc.stderr and "--recover" in proc.stderr


# -- finding 2: the end of a --sim schedule is no stale stream -------------------------------
@pytest.mark.parametrize("speed", ["16", "100"])
def test_the_end_of_a_fast_sim_schedule_reports_no_stale_stream(corpus, tmp_path, capsys, speed):
    from tracksense.drivers.recording.reader import read_recording

    out = tmp_path / f"fast{speed}.mcap"
    argv = ["live", "--sim", "sand:20", "--speed", speed, "--model", corpus["model"], *WIN]
    code, lines, err = _cli([*argv, "-o", out], capsys)
    assert code == 0, err
    live = [json.loads(x) for x in lines]
    rec = read_recording(out)
    # the whole schedule is there (its stamps are host read times on the data clock: at
    # 100x a millisecond of a busy machine is 0.1 s of data, so no upper bound on time)
    assert rec.duration_s >= 20.0 - 0.05
    assert not [d for d in live if d["reason"].startswith("stale")], err
    assert max(d["t"] for d in live) <= rec.duration_s + 1e-6  # nothing after the data
    assert "0 stale reports" in err[-1]
    assert len(rec.classifications) == len(live)
    # live's decisions are replay's of its recording
    code, lines, err = _cli(["replay", out, "--model", corpus["model"], *WIN], capsys)
    assert code == 0, err
    assert [json.loads(x) for x in lines] == live


# -- finding 5: the simulator's options need --sim --------------------------------------------
@pytest.mark.parametrize(
    "argv",
    [
        ["live", "--speed", "4"],
        ["live", "--seed", "4"],
        ["record", "-o", "{out}", "--sim-speed", "4"],
        ["record", "-o", "{out}", "--seed", "4"],
    ],
    ids=["live-speed", "live-seed", "record-sim-speed", "record-seed"],
)
def test_sim_options_without_sim_are_usage_errors(corpus, tmp_path, capsys, argv):
    """Refused before any hardware opens: the bus named here does not exist, so an
    attempt to open it would be exit 1 naming it."""
    out = tmp_path / "x.mcap"
    argv = [a.replace("{out}", str(out)) for a in argv]
    if argv[0] == "live":
        argv += ["--model", corpus["model"], *WIN, "-o", out]
    argv += ["--can-interface", "socketcan", "--can-channel", "nosuchcan9", "--duration", "1"]
    code, lines, err = _cli(argv, capsys)
    option = argv[1] if argv[0] == "live" else argv[3]
    assert code == 2 and lines == [] and len(err) == 1, err
    assert f"{option} needs --sim" in err[0] and "nosuchcan9" not in err[0]
    assert sorted(tmp_path.iterdir()) == []


# -- finding 6: --duration counts data seconds ------------------------------------------------
def test_record_sim_duration_counts_data_seconds(tmp_path, capsys):
    from tracksense.drivers.recording.reader import read_recording

    out = tmp_path / "r.mcap"
    argv = ["record", "--sim", "gravel", "--duration", "6", "--sim-speed", "4", "-o", out]
    code, _lines, err = _cli([*argv, "--quiet"], capsys)
    assert code == 0, err
    # 6 s of data in 1.5 s of playing (it was 6 s of playing: 24 s of data)
    assert read_recording(out).duration_s == pytest.approx(6.0, abs=1.0)


def test_live_sim_duration_counts_data_seconds_and_the_labels_end_with_the_data(
    corpus, tmp_path, capsys
):
    """--duration 12 at 32x: 12 s of the 120 s schedule, the schedule cut there so that its
    end stops the session on the data clock (a wall-clock deadline of 12 / 32 s lost what
    was still in flight), the schedule's labels cut where the recording ends."""
    from tracksense.drivers.recording.reader import read_recording

    out = tmp_path / "short.mcap"
    argv = ["live", "--sim", "asphalt:100,sand:20", "--speed", "32", "--duration", "12"]
    code, lines, err = _cli([*argv, "--model", corpus["model"], *WIN, "-o", out], capsys)
    assert code == 0, err
    rec = read_recording(out)
    hop = float(WIN[3])
    # all of the 12 s played is recorded (less at most the last hops in flight); no more
    # data than the cut schedule holds
    assert 12.0 - 2 * hop <= rec.duration_s <= 12.0 + hop, rec.duration_s
    assert list(rec.labels["label"]) == ["asphalt"] and lines
    assert rec.metadata["terrain_schedule"] == "asphalt:12"  # as driven


def test_cut_schedule_keeps_the_first_seconds_of_data():
    from tracksense.pipeline.live import cut_schedule

    schedule = [("asphalt", 10.0), ("sand", 5.0)]
    assert cut_schedule(schedule, None) == schedule
    assert cut_schedule(schedule, 12.0) == [("asphalt", 10.0), ("sand", 2.0)]
    assert cut_schedule(schedule, 4.0) == [("asphalt", 4.0)]
    assert cut_schedule(schedule, 10.0) == [("asphalt", 10.0)]
    assert cut_schedule(schedule, 60.0) == schedule


def test_help_says_what_duration_counts(capsys):
    from tracksense.pipeline.cli import main

    for command in ("live", "record"):
        with pytest.raises(SystemExit):
            main([command, "--help"])
        text = " ".join(capsys.readouterr().out.split())
        assert "seconds of data" in text and "wall-clock" in text, command


# -- finding 13: the schedule is the recording's ground truth ---------------------------------
def test_live_sim_records_the_schedule_as_labels(corpus, tmp_path, capsys):
    from tracksense.drivers.recording.reader import read_recording
    from tracksense.pipeline.extract import extract_files

    out = tmp_path / "sched.mcap"
    argv = ["live", "--sim", "asphalt:6,sand:6", "--speed", "8", "--model", corpus["model"]]
    code, _lines, err = _cli([*argv, *WIN, "-o", out], capsys)
    assert code == 0, err
    rec = read_recording(out)
    assert rec.finished
    labels = rec.labels
    assert list(labels["label"]) == ["asphalt", "sand"]
    assert list(labels["t"]) == pytest.approx([0.0, 6.0], abs=1e-9)
    assert _cli(["inspect", out], capsys)[0] == 0  # the labelled copy is an intact file
    # the windows take the schedule's terrain, as those of a record --sim file do
    table = extract_files([out], window_s=1.0, hop_s=1.0, workers=1, progress=False).table
    pure = table[~table["label_mixed"]]
    expected = ["asphalt" if t <= 6.0 else "sand" for t in pure["t_end"]]
    assert list(pure["label"]) == expected
