"""The robustness tests' shared pieces: the CLI runner, its one-line rule, the valid corpus.

:func:`run_cli` runs ``tracksense`` in this process; :func:`assert_one_line` checks the CLI
rule (exit 0/1/2, a failure one stderr line naming the command, never a traceback);
:func:`make_table` builds the small labelled table of the ``corpus`` fixture (conftest.py)
the tests damage (test_robustness.py: damaged and hostile files;
test_robustness_arguments.py: numbers, paths and memory).
"""

from __future__ import annotations

import contextlib
import io
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, settings

from tracksense.pipeline.cli import main

__all__ = [
    "FAST",
    "assert_one_line",
    "check",
    "make_table",
    "replay_argv",
    "run_cli",
    "vehicle_text",
]

FAST = settings(
    max_examples=30,
    deadline=None,  # a loaded machine: assert on outcomes, not on time
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
    derandomize=True,  # the same corpus every run: a failure reproduces
)


def run_cli(argv: Sequence[str]) -> tuple[int, str]:
    """Run ``tracksense ARGV`` in this process: (exit code, stderr)."""
    err, out = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        try:
            code = main([str(a) for a in argv])
        except SystemExit as exc:  # argparse: usage errors and --help
            code = exc.code if isinstance(exc.code, int) else 0
    return code, err.getvalue()


def assert_one_line(code: int, err: str, argv: Sequence[str] = ()) -> None:
    """The CLI rule: exit 0/1/2; a failure is one stderr line naming the command."""
    where = f"tracksense {' '.join(map(str, argv))}"
    assert code in (0, 1, 2), f"{where}: exit {code}: {err}"
    assert "Traceback" not in err and "usage:" not in err, f"{where}: {err}"
    lines = [line for line in err.splitlines() if line.strip()]
    assert not any(line[0].isspace() for line in lines), f"{where}: {err}"
    errors = [line for line in lines if ": error: " in line]
    if code != 0:
        assert len(errors) == 1, f"{where}: exit {code} with stderr {err!r}"
        assert errors[0].startswith("tracksense"), errors[0]
    else:
        assert not errors, f"{where}: exit 0 with {errors}"


def check(argv: Sequence[str]) -> int:
    code, err = run_cli(argv)
    assert_one_line(code, err, argv)
    return code


def window_row(features: dict, recording: str, label: str, t_start: float) -> dict:
    """One valid 1 s straight window of a feature table: ``features`` and its bookkeeping."""
    return features | {
        "recording": recording,
        "label": label,
        "t_start": float(t_start),
        "t_end": float(t_start) + 1.0,
        "maneuver": "straight",
        "valid": True,
        "n_imu": 400,
        "n_motor": 100,
        "invalid_reason": "",
        "nan_reasons": "",
    }


def make_table(rng: np.random.Generator, classes: Sequence[str] = ("asphalt", "mud", "sand")):
    """A small labelled feature table: 3 runs per class, 4 windows of 1 s per run."""
    from tracksense.features.table import FEATURE_COLUMNS, rows_to_frame

    rows = [
        window_row({c: rng.normal(k, 1.0) for c in FEATURE_COLUMNS}, f"{label}_{run}", label, w)
        for k, label in enumerate(classes)
        for run in range(3)
        for w in range(4)
    ]
    return rows_to_frame(rows)


def replay_argv(corpus, model: Path) -> list[str]:
    return ["replay", corpus["rec"], "--model", model, "--window", "1", "--hop", "1"]


def vehicle_text() -> str:
    from importlib import resources

    return (resources.files("tracksense") / "vehicles" / "maxxii.toml").read_text()
