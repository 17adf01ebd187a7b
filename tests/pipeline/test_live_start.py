"""A live session that cannot start leaves ``-o`` as it was: an unknown ``--sim`` terrain,
a CAN interface that cannot be opened, ``--temporal physics`` for a model without the
physics recursion; each one line, exit 1, before anything is written (an older recording
at the output path untouched, no new or partial file where there was none)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

OLD = b"an older recording"


def _run(argv: list[str], capsys, code: int = 1) -> list[str]:
    from tracksense.pipeline.cli import main

    assert main(argv) == code
    out, err = capsys.readouterr()
    lines = err.strip().splitlines()
    assert out == "" and len(lines) == 1 and "Traceback" not in lines[0], err
    return lines


def _outputs(folder: Path) -> tuple[Path, Path]:
    old = folder / "old.mcap"
    old.write_bytes(OLD)
    return folder / "new.mcap", old


def _untouched(folder: Path) -> None:
    assert (folder / "old.mcap").read_bytes() == OLD
    assert sorted(p.name for p in folder.iterdir()) == ["old.mcap"]


def test_unknown_sim_terrain_is_one_line_before_the_file(corpus, tmp_path, capsys) -> None:
    folder = tmp_path / "out"
    folder.mkdir()
    for out in _outputs(folder):
        argv = ["live", "--sim", "grass:30", "--model", str(corpus["model"]), "-o", str(out)]
        (line,) = _run(argv, capsys, code=2)  # a typo on the command line: bad usage
        assert "unknown terrain 'grass'" in line and "sand" in line
    _untouched(folder)


def test_can_interface_that_cannot_open_leaves_the_output(corpus, tmp_path, capsys) -> None:
    folder = tmp_path / "out"
    folder.mkdir()
    for out in _outputs(folder):
        argv = ["live", "--model", str(corpus["model"]), "-o", str(out), "--window", "1"]
        argv += ["--hop", "1", "--can-interface", "socketcan", "--can-channel", "nosuchcan9"]
        (line,) = _run(argv, capsys)
        assert "nosuchcan9" in line  # the bus named (no such device, or no socketcan)
    _untouched(folder)


@pytest.mark.parametrize("command", ["live", "replay"])
def test_temporal_physics_needs_a_physics_model(corpus, tmp_path, capsys, command) -> None:
    folder = tmp_path / "out"
    folder.mkdir()
    model = ["--model", str(corpus["model"]), "--temporal", "physics"]
    if command == "live":
        argv = ["live", "--sim", "sand:30", *model, "-o", str(folder / "old.mcap")]
        (folder / "old.mcap").write_bytes(OLD)
    else:
        argv = ["replay", str(corpus["rec"]), *model]
    (line,) = _run(argv, capsys)
    assert "--temporal physics needs a physics model" in line and "model.tsm" in line
    assert "is a gbm model" in line  # as --classifier names it, not the class
    if command == "live":
        _untouched(folder)


def _first_line_then(argv: list[str], sig: int) -> tuple[int, str, str]:
    """Run the CLI, wait for its first stdout line (a decision: data, not a clock), send
    ``sig``; (exit code, first line, stderr)."""
    import os
    import signal
    import subprocess
    import sys

    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "tracksense.pipeline.cli", *argv],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        # as from a terminal: the test worker's own SIGINT disposition is not inherited (a
        # library's C-level handler, e.g. pyarrow's read cancelling, can leave it ignored)
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    first = proc.stdout.readline()
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=300)
    return proc.returncode, first, err


def test_ctrl_c_in_a_paced_replay_says_what_was_decided(corpus, tmp_path) -> None:
    """Ctrl-C: exit 130 and one summary line of the decisions printed so far, as live says
    its summary (a paced replay at 0.5x: the 12 s recording lasts 24 s, the first decision
    comes after 2 s of it, so a busy machine's late start still leaves it running)."""
    import signal

    from tracksense.config import load_vehicle_config
    from tracksense.pipeline.simulate.run import simulate_recording

    rec = simulate_recording(load_vehicle_config(), "sand", 12.0, tmp_path / "r.mcap", seed=2)
    argv = ["replay", str(rec), "--model", str(corpus["model"]), "--realtime"]
    argv += ["--speed", "0.5", "--window", "1", "--hop", "1"]
    code, first, err = _first_line_then(argv, signal.SIGINT)
    assert first.startswith("{"), (first, err)
    lines = [ln for ln in err.splitlines() if ln.startswith("replay:")]
    assert code == 130 and len(lines) == 1 and "interrupted after" in lines[0], err
    assert "Traceback" not in err


def test_sighup_finalises_a_live_recording(corpus, tmp_path) -> None:
    """An ssh link that drops sends SIGHUP: the recording is finished (has its summary),
    as on Ctrl-C."""
    import signal

    from mcap.reader import make_reader

    out = tmp_path / "live.mcap"
    # 8 s of wall time at most: the signal comes after the first decision, long before
    argv = ["live", "--sim", "sand:16", "--model", str(corpus["model"]), "-o", str(out)]
    argv += ["--window", "1", "--hop", "1", "--speed", "2"]
    code, first, err = _first_line_then(argv, signal.SIGHUP)
    assert code == 0 and first.startswith("{"), err
    with out.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics.message_count > 0


def test_a_link_at_the_output_keeps_pointing_at_the_new_recording(corpus, tmp_path) -> None:
    from mcap.reader import make_reader

    from tracksense.pipeline.cli import main

    (tmp_path / "data").mkdir()
    target = tmp_path / "data" / "run.mcap"
    target.write_bytes(OLD)
    link = tmp_path / "latest.mcap"
    link.symlink_to(target)
    argv = ["live", "--sim", "sand:6", "--model", str(corpus["model"]), "-o", str(link)]
    assert main([*argv, "--window", "1", "--hop", "1", "--speed", "4"]) == 0
    assert link.is_symlink() and link.resolve() == target
    with target.open("rb") as f:
        assert make_reader(f).get_summary().statistics.message_count > 0
    assert sorted(p.name for p in target.parent.iterdir()) == ["run.mcap"]


def test_a_device_at_the_output_is_written_in_place(corpus) -> None:
    from tracksense.pipeline.cli import main

    argv = ["live", "--sim", "sand:4", "--model", str(corpus["model"]), "-o", os.devnull]
    assert main([*argv, "--window", "1", "--hop", "1", "--speed", "4"]) == 0
    assert Path(os.devnull).is_char_device()


def test_ctrl_c_while_starting_leaves_the_output(corpus, tmp_path, monkeypatch) -> None:
    """A stop signal caught before the drivers are open (here: at once) ends the session
    with 130 and the older recording at -o as it was, not a 0 s file in its place."""
    import signal

    from tracksense.drivers.stop_signals import StopSignals
    from tracksense.pipeline.cli import main

    install = StopSignals.install

    def caught_at_once(self: StopSignals) -> StopSignals:
        install(self)
        self.received = signal.SIGINT
        return self

    monkeypatch.setattr(StopSignals, "install", caught_at_once)
    folder = tmp_path / "out"
    folder.mkdir()
    (folder / "old.mcap").write_bytes(OLD)
    argv = ["live", "--sim", "sand:6", "--model", str(corpus["model"]), "-o"]
    argv += [str(folder / "old.mcap"), "--window", "1", "--hop", "1"]
    assert main(argv) == 130
    _untouched(folder)


def test_a_terminal_that_hangs_up_stops_the_printing_not_the_session(corpus, tmp_path) -> None:
    """stdout on a real pty whose other end closes after the first decision (an ssh link
    that drops; SIGHUP ignored, as under nohup): writes fail with EIO, the session goes on
    to the schedule's end and finishes its file, exit 0."""
    import signal
    import subprocess
    import sys

    from mcap.reader import make_reader

    out = tmp_path / "live.mcap"
    argv = [sys.executable, "-m", "tracksense.pipeline.cli", "live", "--sim", "sand:12"]
    argv += ["--model", str(corpus["model"]), "-o", str(out), "--window", "1", "--hop", "1"]
    argv += ["--speed", "4"]
    master, slave = os.openpty()
    proc = subprocess.Popen(
        argv,
        stdout=slave,
        stderr=subprocess.PIPE,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
        preexec_fn=lambda: signal.signal(signal.SIGHUP, signal.SIG_IGN),
    )
    os.close(slave)
    got = b""
    while b"\n" not in got:
        got += os.read(master, 4096)
    os.close(master)  # the terminal goes away
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    from tracksense.drivers.recording.reader import read_recording

    with out.open("rb") as f:
        assert make_reader(f).get_summary() is not None  # finished
    # decided to the schedule's end (12 s of 1 s windows), not stopped at the hangup
    assert len(read_recording(out).classifications) >= 9
    assert b"live:" in err and b"Input/output error" not in err
