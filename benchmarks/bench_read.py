"""Reading speed and memory: bare mcap iteration, ``tracksense extract``, ``tracksense replay``.

Measured side by side in one run, each as a whole fresh process pinned to one core (peak
RSS and CPU time from the kernel's rusage of that child, wall time around it; on a shared
machine the CPU time is the steadier figure, the load average is printed with them):
1. the floor: a process that only iterates every message of the file with the mcap library;
2. ``tracksense extract`` of the same file (Parquet out), on recordings of three lengths
   (0.25 h, 1 h and 4 h by default), so that a peak which does not grow with the file shows;
3. ``tracksense replay`` (no --realtime) of the 1 h file, raw frames through the decoders
   (the default for a recording with raw streams) and ``--source decoded``.
The recording: simulated sand, 400 Hz IMU, 2 x 100 Hz motors, raw streams kept (as
bench_extract.py makes it; 4 h is ~620 MiB, simulated once, deleted after unless --keep).
Targets (issue 14): extract peak <= 150 MiB whatever the file size and, on 4 h, within 2x of
the floor's time; replay of 1 h <= 250 MiB and >= 500x real time.

With ``--base TREE`` (a checkout of another commit, e.g. ``git worktree add /tmp/base
<commit>`` or a clone), ``extract`` of that tree runs beside this one's on each recording,
both through the same launcher (the tree's own packages, not the installed ones), their
CPU time and peak printed side by side and their Parquet files compared (identical bytes,
or the largest difference per column).

Reproduce: .venv/bin/python benchmarks/bench_read.py [--hours 1] [--short-hours 0.25]
[--long-hours 4] [--keep] [--base TREE] [--no-replay]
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

# what ``tracksense extract`` imports (no pandas: the table is written from numpy columns;
# pyarrow.parquet without the cloud filesystems, as its write loads it)
IMPORTS = """
import scipy.signal, scipy.ndimage, mcap.reader, zstandard
import tracksense.pipeline.cli, tracksense.pipeline.extract, tracksense.features.windows
tracksense.pipeline.extract.load_local_parquet()
"""


# ``tracksense`` from the source tree named first (its package-dir layout: tracksense/ and
# the drivers/, features/, classifiers/, pipeline/ folders beside it), not the installed one
FROM_TREE = """
import importlib.util, runpy, sys
tree = sys.argv.pop(1)
sys.meta_path[:] = [f for f in sys.meta_path if "__editable__" not in getattr(f, "__module__", "")]
spec = importlib.util.spec_from_file_location(
    "tracksense", f"{tree}/tracksense/__init__.py",
    submodule_search_locations=[f"{tree}/tracksense", tree],
)
module = importlib.util.module_from_spec(spec)
sys.modules["tracksense"] = module
spec.loader.exec_module(module)
sys.argv[0] = "tracksense"
runpy.run_module("tracksense.pipeline.cli", run_name="__main__")
"""
REPO = Path(__file__).resolve().parents[1]


def tree_cli(tree: Path) -> list[str]:
    """The ``tracksense`` command line of the source tree ``tree``."""
    return [PY, "-c", FROM_TREE, str(tree)]


def compare_tables(a: Path, b: Path) -> str:
    """One line: identical bytes, equal tables, or where two Parquet tables differ."""
    if a.read_bytes() == b.read_bytes():
        return "identical Parquet bytes"
    import numpy as np
    import pyarrow.parquet as pq

    ta, tb = pq.read_table(a), pq.read_table(b)
    if ta.schema.metadata != tb.schema.metadata:
        return "schema metadata differ"
    if ta.column_names != tb.column_names or ta.num_rows != tb.num_rows:
        return f"shapes differ: {ta.shape} vs {tb.shape}"
    worst, where, other = 0.0, "", []
    for name in ta.column_names:
        x, y = ta[name].to_numpy(zero_copy_only=False), tb[name].to_numpy(zero_copy_only=False)
        if x.dtype.kind != "f":
            if not np.array_equal(x, y):
                other.append(name)
            continue
        both = np.isfinite(x) & np.isfinite(y)
        if not np.array_equal(np.isnan(x), np.isnan(y)):
            other.append(name)
        scale = np.maximum(np.abs(x[both]), np.abs(y[both]))
        rel = np.abs(x[both] - y[both]) / np.where(scale > 0, scale, 1.0)
        if rel.size and rel.max() > worst:
            worst, where = float(rel.max()), name
    if other:
        return f"values differ in {', '.join(other[:5])}"
    return f"same rows, numbers within {worst:.1e} relative (largest in {where})"


def measure(cmd: list[str]) -> tuple[float, float, float]:
    """(wall s, CPU s, peak RSS MiB) of one child process run to completion."""
    from _common import measure_process

    wall, cpu, rss, code, err = measure_process(cmd, site=False)
    if code != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({code}): {err.strip()[-300:]}")
    return wall, cpu, rss


def best(cmd: list[str], repeats: int) -> tuple[float, float, float]:
    """Fastest wall and CPU time and the highest peak over ``repeats`` runs."""
    runs = [measure(cmd) for _ in range(repeats)]
    return min(r[0] for r in runs), min(r[1] for r in runs), max(r[2] for r in runs)


def load() -> str:
    return " ".join(f"{x:.1f}" for x in os.getloadavg())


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
    ap.add_argument("--hours", type=float, default=1.0, help="the replayed recording")
    ap.add_argument("--short-hours", type=float, default=0.25, help="a shorter extract")
    ap.add_argument("--long-hours", type=float, default=4.0, help="a longer one (0: none)")
    ap.add_argument("--keep", action="store_true", help="keep the long recording")
    ap.add_argument("--repeats", type=int, default=1, help="runs of each command (best time)")
    ap.add_argument("--model", help="model file for replay (default: train a small one)")
    ap.add_argument("--base", help="another source tree: its extract beside this one's")
    ap.add_argument("--no-replay", action="store_true", help="skip the replay rows")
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
    main_s, short_s, long_s = (3600 * h for h in (args.hours, args.short_hours, args.long_hours))
    rec = ensure_recording(cache / f"sand_{main_s:.0f}s.mcap", main_s, seed=11)
    sizes = [(ensure_recording(cache / f"sand_{short_s:.0f}s.mcap", short_s, seed=12), short_s)]
    sizes.append((rec, main_s))
    long_rec = cache / f"sand_{long_s:.0f}s.mcap"
    if long_s > 0:
        sizes.append((ensure_recording(long_rec, long_s, seed=13), long_s))
    model = None if args.no_replay else Path(args.model) if args.model else ensure_model(cache)
    out = cache / "features.parquet"
    base_out = cache / "features_base.parquet"
    loads = [load()]
    sides: list[tuple[str, float, tuple[float, float, float], tuple[float, float, float]]] = []
    equal: list[str] = []

    rows: list[tuple[str, float, tuple[float, float, float]]] = []  # (what, data s, figures)
    rows.append(("imports of extract (scipy.signal, pyarrow, ...), no data", 0, best(
        [PY, "-c", IMPORTS], args.repeats)))  # fmt: skip
    ratios = []
    for path, secs in sizes:
        bare = best([PY, "-c", BARE, str(path)], args.repeats)
        rows.append((f"bare mcap iteration, {secs / 3600:g} h", secs, bare))
        if args.base:  # both trees through the same launcher, runs interleaved
            this = [*tree_cli(REPO), "extract", str(path), "-o", str(out), "--quiet"]
            that = [*tree_cli(Path(args.base)), "extract", str(path), "-o", str(base_out)]
            runs = [(measure(this), measure([*that, "--quiet"])) for _ in range(args.repeats)]
            ext = tuple(f([r[0][i] for r in runs]) for i, f in enumerate((min, min, max)))
            old = tuple(f([r[1][i] for r in runs]) for i, f in enumerate((min, min, max)))
            sides.append((f"{secs / 3600:g} h", secs, old, ext))  # type: ignore[arg-type]
            equal.append(f"{secs / 3600:g} h: {compare_tables(base_out, out)}")
        else:
            cmd = [*TRACKSENSE, "extract", str(path), "-o", str(out), "--quiet"]
            ext = best(cmd, args.repeats)
        rows.append((f"tracksense extract, {secs / 3600:g} h", secs, ext))  # type: ignore[arg-type]
        ratios.append((secs, bare, ext))
    replays = []
    for source in () if model is None else ("auto", "decoded"):
        cmd = [*TRACKSENSE, "replay", str(rec), "--model", str(model), "--source", source]
        got = best(cmd, args.repeats)
        what = "raw frames decoded again" if source == "auto" else "--source decoded"
        rows.append((f"tracksense replay, {args.hours:g} h, {what}", main_s, got))
        replays.append((what, got))
    loads.append(load())
    if long_s > 0 and not args.keep:
        long_rec.unlink(missing_ok=True)

    size = rec.stat().st_size / 2**20
    print(f"\nrecording: {rec.name} ({size:.0f} MiB) and others, one core (taskset -c 0), "
          f"best of {args.repeats}; load average {loads[0]} before, {loads[1]} after")  # fmt: skip
    print(f"{'process':<60}{'wall s':>8}{'CPU s':>8}{'x real (wall)':>15}{'x real (CPU)':>14}"
          f"{'peak MiB':>10}")  # fmt: skip
    for what, secs, (wall, cpu, rss) in rows:
        xw = f"{secs / wall:.0f}x" if secs else ""
        xc = f"{secs / cpu:.0f}x" if secs else ""
        print(f"{what:<60}{wall:>8.2f}{cpu:>8.2f}{xw:>15}{xc:>14}{rss:>10.1f}")
    for secs, (bw, bc, _), (ew, ec, em) in ratios:
        print(f"extract {secs / 3600:g} h: {ew / bw:.2f}x the bare floor's wall time, "
              f"{ec / bc:.2f}x its CPU time; peak {em:.0f} MiB (target <= 150)")  # fmt: skip
    for what, (wall, cpu, rss) in replays:
        print(f"replay {args.hours:g} h, {what}: {main_s / wall:.0f}x real time (wall), "
              f"{main_s / cpu:.0f}x (CPU) (target >= 500x); "
              f"peak {rss:.0f} MiB (target <= 250)")  # fmt: skip
    if sides:
        print(f"\nextract, {args.base} (base) beside this tree, runs interleaved, best of "
              f"{args.repeats} (CPU time: the machine is shared)")  # fmt: skip
        print(f"{'recording':<12}{'base CPU s':>12}{'this CPU s':>12}{'ratio':>8}"
              f"{'base peak':>11}{'this peak':>11}   table")  # fmt: skip
        for (what, _secs, (_, bc, bm), (_, tc, tm)), same in zip(sides, equal, strict=True):
            print(f"{what:<12}{bc:>12.2f}{tc:>12.2f}{tc / bc:>8.3f}{bm:>11.1f}{tm:>11.1f}   "
                  f"{same.split(': ', 1)[1]}")  # fmt: skip
    print(f"reproduce: .venv/bin/python benchmarks/bench_read.py --hours {args.hours:g} "
          f"--short-hours {args.short_hours:g} --long-hours {args.long_hours:g} "
          f"--repeats {args.repeats}" + (f" --base {args.base}" if args.base else "")
          + (" --no-replay" if args.no_replay else ""))  # fmt: skip


if __name__ == "__main__":
    main()
