"""Hostile inputs to the command line: what each costs before its one-line refusal.

Each case runs as its own process (a tiny fork parent reads the child's peak RSS from the
kernel's rusage, as bench_read does); printed side by side with the start-up floor
(``tracksense --version``) and with the work a bad output path used to waste (a real
``train`` on the same table). Inputs are built in a temporary folder from the sample
recordings in ``recordings/``.

Reproduce: .venv/bin/python benchmarks/bench_hostile.py
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PY = sys.executable
CLI = [PY, "-m", "tracksense.pipeline.cli"]
WRAP = """
import os, sys, time
t0 = time.perf_counter()
pid = os.fork()
if pid == 0:
    fd = os.open(sys.argv[1], os.O_WRONLY | os.O_CREAT | os.O_TRUNC)
    os.dup2(fd, 2)
    out = os.open(os.devnull, os.O_WRONLY)
    os.dup2(out, 1)
    os.execvp(sys.argv[2], sys.argv[2:])
_, status, usage = os.wait4(pid, 0)
print(time.perf_counter() - t0, usage.ru_maxrss, os.waitstatus_to_exitcode(status))
"""


def measure(cmd: list[str], tmp: Path) -> tuple[int, float, float, str]:
    """(exit code, wall s, peak RSS MiB, last stderr line) of one child process."""
    err = tmp / "stderr.txt"
    done = subprocess.run(
        [PY, "-S", "-c", WRAP, str(err), *map(str, cmd)], capture_output=True, text=True
    )
    wall, rss_kib, code = done.stdout.split()[-3:]
    lines = [line for line in err.read_text(errors="replace").splitlines() if line.strip()]
    return int(code), float(wall), int(rss_kib) / 1024, lines[-1] if lines else ""


def model_bomb(tmp: Path, table: Path) -> Path:
    """A model file listing a 1 GiB member (zeros, deflated) with its true digest."""
    good = tmp / "good.tsm"
    subprocess.run(
        [*CLI, "train", table, "--classifier", "gbm", "-o", good, "--no-calibration", "--no-gate"],
        check=True,
        capture_output=True,
    )
    sys.path.insert(0, str(ROOT / "tests"))
    from model_bomb import write_member_bomb

    return write_member_bomb(good, tmp / "bomb.tsm", 1 << 30)


def _inputs(tmp: Path, recordings: list[Path]) -> tuple[Path, Path, Path]:
    """The hostile inputs in ``tmp``: a table of the recordings, a model bomb, two vehicle
    files (absurd IMU rate, Latin-1) and a table without one usable feature."""
    table = tmp / "table.parquet"
    subprocess.run(
        [*CLI, "extract", *recordings, "-o", table, "--window", "4", "--hop", "2", "--quiet"],
        check=True,
        capture_output=True,
    )
    bomb = model_bomb(tmp, table)
    vehicle = (ROOT / "tracksense" / "vehicles" / "maxxii.toml").read_text()
    (tmp / "fast.toml").write_text(vehicle.replace("imu_rate_hz = 400.0", "imu_rate_hz = 1e9"))
    (tmp / "latin1.toml").write_bytes(vehicle.replace("maXXII", "caf\xe9").encode("latin-1"))
    import pandas as pd

    from tracksense.features.table import FEATURE_COLUMNS

    frame = pd.read_parquet(table)
    frame[[c for c in frame.columns if c in FEATURE_COLUMNS]] = float("nan")
    nan_table = tmp / "nan.parquet"
    frame.to_parquet(nan_table)
    return table, bomb, nan_table


def _cases(tmp: Path, rec: Path, table: Path, bomb: Path, nan_table: Path) -> list:
    """(label, argv) of each measured command."""
    return [
        ("start-up floor: tracksense --version", ["--version"]),
        (
            "train, good -o (the fit a bad -o used to waste)",
            ["train", table, "--classifier", "gbm", "-o", tmp / "m.tsm"],
        ),
        (
            "train, -o into a missing folder",
            ["train", table, "--classifier", "gbm", "-o", tmp / "missing" / "m.tsm"],
        ),
        (
            f"replay, model file of {bomb.stat().st_size / 2**20:.2f} MiB listing 1 GiB",
            ["replay", rec, "--model", bomb],
        ),
        (
            "simulate --duration 1e12",
            ["simulate", "--terrain", "sand", "--duration", "1e12", "-o", tmp / "s.mcap"],
        ),
        (
            "simulate --duration 6e5 (a week's cap passed)",
            ["simulate", "--terrain", "sand", "--duration", "6e5", "-o", tmp / "s.mcap"],
        ),
        (
            "simulate, vehicle imu_rate_hz = 1e9",
            [
                "simulate",
                "--config",
                tmp / "fast.toml",
                "--terrain",
                "sand",
                "-o",
                tmp / "s.mcap",
            ],
        ),
        (
            "simulate, Latin-1 vehicle file",
            [
                "simulate",
                "--config",
                tmp / "latin1.toml",
                "--terrain",
                "sand",
                "-o",
                tmp / "s.mcap",
            ],
        ),
        (
            "evaluate, no usable feature",
            ["evaluate", nan_table, "--classifier", "gbm", "--report", tmp / "r"],
        ),
        (
            "evaluate --folds 200 --cv window",
            [
                "evaluate",
                table,
                "--classifier",
                "gbm",
                "--report",
                tmp / "r",
                "--folds",
                "200",
                "--cv",
                "window",
            ],
        ),
        (
            "extract --window 1000 (longer than the recording)",
            ["extract", rec, "-o", tmp / "f.csv", "--window", "1000", "--quiet"],
        ),
        (
            "extract --scheduler notaurl",
            ["extract", rec, "-o", tmp / "f.csv", "--engine", "dask", "--scheduler", "notaurl"],
        ),
    ]


def main() -> None:
    recordings = sorted((ROOT / "recordings").glob("*.mcap"))
    with tempfile.TemporaryDirectory() as name:
        tmp = Path(name)
        table, bomb, nan_table = _inputs(tmp, recordings)
        cases = _cases(tmp, recordings[0], table, bomb, nan_table)
        print(f"{'case':<56}{'exit':>5}{'wall s':>8}{'peak MiB':>10}   stderr (last line)")
        for label, argv in cases:
            code, wall, rss, line = measure([*CLI, *argv], tmp)
            shown = line.replace(str(tmp), "TMP").replace(str(ROOT), ".")[:110]
            print(f"{label:<56}{code:>5}{wall:>8.2f}{rss:>10.0f}   {shown}", flush=True)
    print("reproduce: .venv/bin/python benchmarks/bench_hostile.py")


if __name__ == "__main__":
    main()
