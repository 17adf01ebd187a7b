"""Reading speed and memory: bare mcap iteration, ``tracksense extract``, ``tracksense replay``.

Measured side by side in one run, each as a whole fresh process pinned to one core (peak
RSS from the kernel's rusage of that child, wall time around it):
1. the floor: a process that only iterates every message of the file with the mcap library;
2. ``tracksense extract`` of the same file (Parquet out), on recordings of two lengths, so
   that a peak which does not grow with the file shows;
3. ``tracksense replay`` (no --realtime), raw frames through the decoders (the default for a
   recording with raw streams) and ``--source decoded``.
The recording: simulated sand, 400 Hz IMU, 2 x 100 Hz motors, raw streams kept (as
bench_extract.py makes it). Targets (issue 14): extract peak <= 150 MiB whatever the file
size and within 2x of the floor's time; replay of 1 h <= 250 MiB and >= 500x real time.

Reproduce: .venv/bin/python benchmarks/bench_read.py [--hours 1] [--short-hours 0.25]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

PY = sys.executable
TRACKSENSE = [PY, "-m", "tracksense.pipeline.cli"]

BARE = """
import sys
from mcap.reader import make_reader
with open(sys.argv[1], "rb") as f:
    n = sum(1 for _ in make_reader(f).iter_messages())
print(n)
"""

IMPORTS = """
import pandas, pyarrow.parquet, scipy.signal, scipy.ndimage, mcap.reader, zstandard
import tracksense.pipeline.extract, tracksense.features.windows
"""


def _pinned(cmd: list[str]) -> list[str]:
    from shutil import which

    return ["taskset", "-c", "0", *cmd] if which("taskset") else cmd


# A tiny parent for each measured command: Linux keeps a process's peak RSS across fork and
# exec, so a child forked from this (large) process would report this process's RSS.
WRAP = """
import os, sys, time
t0 = time.perf_counter()
pid = os.fork()
if pid == 0:
    os.execvp(sys.argv[1], sys.argv[1:])
_, status, usage = os.wait4(pid, 0)
print(time.perf_counter() - t0, usage.ru_maxrss, os.waitstatus_to_exitcode(status))
"""


def measure(cmd: list[str]) -> tuple[float, float]:
    """(wall s, peak RSS MiB) of one child process run to completion."""
    done = subprocess.run(
        [PY, "-S", "-c", WRAP, *_pinned(cmd)], capture_output=True, text=True, check=False
    )
    wall, rss_kib, code = done.stdout.split()[-3:]
    if int(code) != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({code}): {done.stderr.strip()[-300:]}")
    return float(wall), int(rss_kib) / 1024  # Linux: ru_maxrss in KiB


def best(cmd: list[str], repeats: int) -> tuple[float, float]:
    runs = [measure(cmd) for _ in range(repeats)]
    return min(r[0] for r in runs), max(r[1] for r in runs)


def ensure_recording(path: Path, seconds: float, seed: int) -> Path:
    if not path.exists():  # in a child: the simulator's memory is not this process's
        tmp = path.with_suffix(".part")
        print(f"simulating {seconds:.0f} s -> {path}", flush=True)
        code = (
            "import sys; from tracksense.config import load_vehicle_config; "
            "from tracksense.pipeline.simulate.run import simulate_recording; "
            "simulate_recording(load_vehicle_config(), 'sand', float(sys.argv[1]), sys.argv[2], "
            "seed=int(sys.argv[3]))"
        )
        subprocess.run([PY, "-c", code, str(seconds), str(tmp), str(seed)], check=True)
        tmp.rename(path)
    return path


def ensure_model(cache: Path) -> Path:
    """A small gbm model file made by the CLI (simulate a campaign, extract, train)."""
    model = cache / "gbm.tsm"
    if model.exists():
        return model
    camp, table = cache / "campaign", str(cache / "camp.parquet")
    print("training a small gbm for replay (simulate, extract, train) ...", flush=True)
    run = [*TRACKSENSE, "simulate", "--campaign", "--runs-per-terrain", "2", "--duration", "60"]
    subprocess.run([*run, "--out-dir", str(camp), "--workers", "2"], check=True)
    files = [str(p) for p in sorted(camp.glob("*.mcap"))]
    subprocess.run([*TRACKSENSE, "extract", *files, "-o", table, "--quiet"], check=True)
    train = [*TRACKSENSE, "train", table, "--classifier", "gbm", "-o", str(model)]
    subprocess.run(train, check=True)
    return model


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, default=1.0, help="length of the main recording")
    ap.add_argument("--short-hours", type=float, default=0.25, help="the second extract size")
    ap.add_argument("--repeats", type=int, default=1, help="runs of each command (best time)")
    ap.add_argument("--model", help="model file for replay (default: train a small one)")
    ap.add_argument(
        "--cache",
        default=os.environ.get(
            "TRACKSENSE_BENCH_CACHE", str(Path(tempfile.gettempdir()) / "tracksense-bench-read")
        ),
        help="where recordings and the model are kept between runs",
    )
    args = ap.parse_args()
    cache = Path(args.cache)
    cache.mkdir(parents=True, exist_ok=True)
    long_s, short_s = 3600 * args.hours, 3600 * args.short_hours
    rec = ensure_recording(cache / f"sand_{long_s:.0f}s.mcap", long_s, seed=11)
    short = ensure_recording(cache / f"sand_{short_s:.0f}s.mcap", short_s, seed=12)
    model = Path(args.model) if args.model else ensure_model(cache)
    out = cache / "features.parquet"

    rows: list[tuple[str, float, float, float]] = []  # (what, data s, wall s, peak MiB)
    wall, rss = best([PY, "-c", IMPORTS], args.repeats)
    rows.append(("imports of extract (pandas, pyarrow, scipy.signal, ...), no data", 0, wall, rss))
    for path, secs in ((short, short_s), (rec, long_s)):
        wall, rss = best([PY, "-c", BARE, str(path)], args.repeats)
        rows.append((f"bare mcap iteration, {secs / 3600:g} h", secs, wall, rss))
        cmd = [*TRACKSENSE, "extract", str(path), "-o", str(out), "--quiet"]
        wall, rss = best(cmd, args.repeats)
        rows.append((f"tracksense extract, {secs / 3600:g} h", secs, wall, rss))
    for source in ("auto", "decoded"):
        cmd = [*TRACKSENSE, "replay", str(rec), "--model", str(model), "--source", source]
        wall, rss = best(cmd, args.repeats)
        what = "raw frames decoded again" if source == "auto" else "--source decoded"
        rows.append((f"tracksense replay, {args.hours:g} h, {what}", long_s, wall, rss))

    size = rec.stat().st_size / 2**20
    print(f"\nrecording: {rec.name} ({size:.0f} MiB), one core (taskset -c 0), best of "
          f"{args.repeats}")  # fmt: skip
    print(f"{'process':<62}{'wall s':>9}{'x real time':>13}{'peak MiB':>10}")
    for what, secs, wall, rss in rows:
        factor = f"{secs / wall:.0f}x" if secs else ""
        print(f"{what:<62}{wall:>9.2f}{factor:>13}{rss:>10.1f}")
    bare = {w: (t, m) for w, _, t, m in rows if w.startswith("bare")}
    ext = {w: (t, m) for w, _, t, m in rows if w.startswith("tracksense extract")}
    for (_, (bt, _)), (ew, (et, em)) in zip(bare.items(), ext.items(), strict=True):
        print(f"{ew}: {et / bt:.2f}x the bare floor's time; peak {em:.0f} MiB (target <= 150)")
    rt, rm = rows[-2][2], rows[-2][3]
    print(f"replay (default source): {long_s / rt:.0f}x real time (target >= 500x), "
          f"peak {rm:.0f} MiB (target <= 250)")  # fmt: skip
    print(f"reproduce: .venv/bin/python benchmarks/bench_read.py --hours {args.hours:g} "
          f"--short-hours {args.short_hours:g} --repeats {args.repeats}")  # fmt: skip


if __name__ == "__main__":
    main()
