"""A live session that cannot start leaves ``-o`` as it was: an unknown ``--sim`` terrain,
a CAN interface that cannot be opened, ``--temporal physics`` for a model without the
physics recursion; each one line, exit 1, before anything is written (an older recording
at the output path untouched, no new or partial file where there was none)."""

from __future__ import annotations

from pathlib import Path

import pytest

OLD = b"an older recording"


def _run(argv: list[str], capsys) -> list[str]:
    from tracksense.pipeline.cli import main

    assert main(argv) == 1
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
        (line,) = _run(argv, capsys)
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
    if command == "live":
        _untouched(folder)
