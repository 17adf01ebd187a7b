"""Offline extraction speed: a 1-hour recording, and a fleet of 20 on dask.distributed.

Measured side by side in one run:
1. the bare floor: a fresh process that only iterates every message of the file with the
   mcap library (imports included; in log-time order, chunk by chunk through the index, as
   bench_read.py: ``log_time_order=False`` reads the whole file into memory first);
2. ``tracksense extract`` on the same file, whole process, pinned to one core;
   ratio 1 = real time / extract wall time (target >= 1000x), ratio 2 = extract / floor,
   in wall and in CPU time (the steadier figure on a shared machine), and each process's
   peak RSS (issue 14: extract <= 150 MiB);
3. 20 recordings on a dask LocalCluster with 1 worker, then with 2 workers (cluster start-up
   excluded, identical tables checked); ratio = t(1 worker) / t(2 workers) (target >= 1.7x).
4. ``--per-window SECONDS`` (only that): the feature computation in-process on a simulated
   recording's decoded streams, CPU time: offline, pushes of ``extract``'s size (best of
   3); live, 50 ms pushes of both streams (as the live readers hand them over, early close
   on), the CPU of each push that closes a window (p50 / p99: the window's critical path)
   and of all pushes per window (``--cold``: 32 MiB touched before each window end).
   ``--against REV`` (with ``--per-window``): the live closing push of this tree and of git
   revision REV (``git archive`` into a temporary folder, imported ahead of the installed
   package), warm and cold, each a fresh process, alternating ``--repeats`` times; and the
   largest relative difference of their feature rows by column group.

Reproduce: .venv/bin/python benchmarks/bench_extract.py [--hours 1] [--fleet 20] [--repeats 3]
[--per-window 600 [--cold] [--against REV]]
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
PY = sys.executable

BARE = """
import sys
from mcap.reader import make_reader
with open(sys.argv[1], "rb") as f:
    n = sum(1 for _ in make_reader(f).iter_messages())
print(n)
"""


def _ensure(path: Path, terrain: str, seconds: float, seed: int) -> Path:
    if not path.exists():
        from tracksense.config import load_vehicle_config
        from tracksense.pipeline.simulate.run import simulate_recording

        tmp = path.with_suffix(".part")
        simulate_recording(load_vehicle_config(), terrain, seconds, tmp, seed=seed)
        tmp.rename(path)
    return path


def _has_taskset() -> bool:
    from shutil import which

    return which("taskset") is not None


def _measured(cmd: list[str], repeats: int) -> tuple[float, float, float]:
    """(fastest wall s, fastest CPU s, highest peak RSS MiB) of ``cmd`` run whole on one
    core ``repeats`` times (CPU time is the steadier figure on a shared machine)."""
    from _common import measure_process

    runs = []
    for _ in range(repeats):
        wall, cpu, rss, code, err = measure_process(cmd, site=False)
        if code != 0:
            raise SystemExit(f"{' '.join(cmd)} failed ({code}): {err.strip()[-300:]}")
        runs.append((wall, cpu, rss))
    return min(r[0] for r in runs), min(r[1] for r in runs), max(r[2] for r in runs)


def bench_one_hour(cache: Path, hours: float, repeats: int) -> dict[str, float]:
    seconds = 3600 * hours
    rec = _ensure(cache / f"sand_{seconds:.0f}s.mcap", "sand", seconds, seed=11)
    out = cache / "hour.parquet"
    bare = _measured([PY, "-c", BARE, str(rec)], repeats)
    cmd = [PY, "-m", "tracksense.pipeline.cli", "extract", str(rec), "-o", str(out), "--quiet"]
    extract = _measured(cmd, repeats)
    return {
        "recording_s": seconds,
        "file_mb": rec.stat().st_size / 1e6,
        "bare_iter_s": bare[0],
        "bare_cpu_s": bare[1],
        "bare_peak_mib": bare[2],
        "extract_s": extract[0],
        "extract_cpu_s": extract[1],
        "extract_peak_mib": extract[2],
        "realtime_x": seconds / extract[0],
        "extract_over_floor": extract[0] / bare[0],
        "extract_over_floor_cpu": extract[1] / bare[1],
    }


def bench_fleet(cache: Path, n: int, seconds: float) -> dict[str, float]:
    from dask.distributed import Client, LocalCluster

    from tracksense.pipeline.extract import extract_job

    terrains = ("asphalt", "gravel", "mud", "sand")
    paths = [
        _ensure(
            cache / f"fleet_{seconds:.0f}s_{i:02d}.mcap", terrains[i % 4], seconds, seed=100 + i
        )
        for i in range(n)
    ]
    jobs = [(str(p), None, None, None) for p in paths]
    timings: dict[int, float] = {}
    tables = {}
    for workers in (1, 2):
        with (
            LocalCluster(
                n_workers=workers,
                threads_per_worker=1,
                processes=True,
                dashboard_address=None,
                host="127.0.0.1",
            ) as cluster,
            Client(cluster) as client,
        ):
            client.run(lambda: __import__("tracksense.pipeline.extract"))  # warm imports
            t0 = time.perf_counter()
            results = client.gather(client.map(extract_job, jobs, pure=False))
            timings[workers] = time.perf_counter() - t0
            tables[workers] = [r[1] for r in results]
    # extract_job returns FeatureColumns (numpy columns): compared as their DataFrames
    pairs = zip(tables[1], tables[2], strict=True)
    identical = all(a is not None and a.frame().equals(b.frame()) for a, b in pairs)
    return {
        "recordings": n,
        "seconds_each": seconds,
        "one_worker_s": timings[1],
        "two_workers_s": timings[2],
        "speedup": timings[1] / timings[2],
        "identical": float(identical),
    }


def _decoded(path: Path) -> tuple[Any, Any]:
    """The decoded IMU and motor streams of a recording, as ``extract`` pushes them:
    (7, n) and (5, n) arrays, t [s] from the origin first."""
    import numpy as np

    from tracksense.drivers.recording import topics
    from tracksense.drivers.recording.reader import open_stream
    from tracksense.drivers.recording.stream import with_origin

    # the protobuf columns in the order push_imu / push_motors take them
    imu_cols = ("acc_x", "acc_y", "acc_z", "gyro_x", "gyro_y", "gyro_z")
    motor_cols = ("current_left", "current_right", "track_speed_left", "track_speed_right")
    names = {topics.TOPIC_IMU: imu_cols, topics.TOPIC_MOTORS: motor_cols}
    parts: dict[str, list[Any]] = {k: [] for k in names}
    for origin, chunk in with_origin(open_stream(path, columns=names)):
        for topic, (t, cols) in chunk.blocks.items():
            if origin is not None and topic in names:
                parts[topic].append(
                    np.stack([(t - origin) / 1e9, *(cols[n] for n in names[topic])])
                )
    imu, mot = (np.concatenate(parts[k], axis=1) for k in names)
    return imu, mot


def bench_per_window(cache: Path, seconds: float, cold: bool) -> None:
    """In-process feature CPU per window, offline (extract's pushes) and live (50 ms)."""
    import numpy as np

    from tracksense.config import load_vehicle_config
    from tracksense.features.warm_start import warm_window
    from tracksense.features.windows import StreamingExtractor
    from tracksense.pipeline.extract_recording import PUSH_SAMPLES

    config = load_vehicle_config()
    imu, mot = _decoded(_ensure(cache / f"gravel_{seconds:.0f}s.mcap", "gravel", seconds, 5))
    warm_window(config)
    # offline: pushes of PUSH_SAMPLES samples of both streams, as extract makes them
    span = PUSH_SAMPLES / (config.sensors.imu_rate_hz + config.sensors.motor_rate_hz)
    cuts = np.arange(min(imu[0, 0], mot[0, 0]), max(imu[0, -1], mot[0, -1]) + span, span)
    ci, cm = np.searchsorted(imu[0], cuts), np.searchsorted(mot[0], cuts)
    best = math.inf
    for _ in range(3):
        ex, n = StreamingExtractor(config, on_warning=lambda _line: None), 0
        t0 = time.process_time()
        for k in range(cuts.size - 1):
            n += len(ex.push_imu(*imu[:, ci[k] : ci[k + 1]]))
            n += len(ex.push_motors(*mot[:, cm[k] : cm[k + 1]]))
        n += len(ex.flush())
        best = min(best, time.process_time() - t0)
    print(
        f"offline, {n} windows: {best / n * 1e3:.2f} ms CPU a window, "
        f"{best / seconds * 3600:.2f} s per hour of data (best of 3)"
    )
    c, rows, total = _live(config, imu, mot, cold)
    print(
        f"live (50 ms pushes{', cold' if cold else ''}), {len(rows)} windows: the closing push "
        f"p50 / p99 {np.median(c):.2f} / {np.percentile(c, 99):.2f} ms CPU; all pushes "
        f"{total / len(rows) * 1e3:.2f} ms CPU a window"
    )


def _live(config: Any, imu: Any, mot: Any, cold: bool) -> tuple[Any, list[dict[str, Any]], float]:
    """The live loop's 50 ms pushes: CPU [ms] of each push that closes a window (the first
    left out), the rows, and the CPU [s] of all pushes."""
    import numpy as np

    from tracksense.features.windows import StreamingExtractor

    ex = StreamingExtractor(config, on_warning=lambda _line: None, close_early=("imu", "motors"))
    edges = np.arange(min(imu[0, 0], mot[0, 0]), max(imu[0, -1], mot[0, -1]) + 0.1, 0.05)
    ii, mi = np.searchsorted(imu[0], edges), np.searchsorted(mot[0], edges)
    junk = np.zeros(1 << 22) if cold else None
    closing, rows, total = [], [], time.thread_time()
    for k in range(edges.size - 1):
        if junk is not None and ex.next_window_end - edges[k] < 0.06:
            junk += 1.0  # another program ran: the window starts with cold caches
        t = time.thread_time()
        got = ex.push_motors(*mot[:, mi[k] : mi[k + 1]]) + ex.push_imu(*imu[:, ii[k] : ii[k + 1]])
        if got:
            closing.append(time.thread_time() - t)
            rows += got
    return np.array(closing[1:]) * 1e3, rows, time.thread_time() - total


def _child(cache: Path, seconds: float, out: str) -> None:
    """One side of --against, in its own process: the closing pushes warm and cold and
    the feature rows, saved to ``out`` (.npz)."""
    import numpy as np

    from tracksense.config import load_vehicle_config
    from tracksense.features.table import FEATURE_COLUMNS
    from tracksense.features.warm_start import warm_window

    config = load_vehicle_config()
    imu, mot = _decoded(_ensure(cache / f"gravel_{seconds:.0f}s.mcap", "gravel", seconds, 5))
    warm_window(config)
    warm, rows, _ = _live(config, imu, mot, cold=False)
    cold, _, _ = _live(config, imu, mot, cold=True)
    table = np.array([[r[c] for c in FEATURE_COLUMNS] for r in rows], dtype=float)
    np.savez(out, warm=warm, cold=cold, rows=table, columns=np.array(FEATURE_COLUMNS))


def _group(column: str) -> str:
    """The column family a feature column belongs to, for the difference report."""
    for key, name in (
        ("_per_motion", "per-motion"), ("_per_speed", "per-motion"), ("imu_", "imu band powers"),
        ("acc_h", "harmonics"), ("acc_bp", "acc band powers"), ("current", "current"),
        ("equivalent", "equivalent track"), ("_std", "imu std"), ("yaw_rate_abs", "|yaw rate|"),
    ):  # fmt: skip
        if key in column:
            return name
    return "means, attitude, manoeuvre, mu_r"


def bench_against(cache: Path, seconds: float, rev: str, repeats: int) -> None:
    """The live closing push of this tree and of ``rev``, side by side (alternating fresh
    processes), and the largest relative difference of their rows by column group."""
    import subprocess

    import numpy as np

    _ensure(cache / f"gravel_{seconds:.0f}s.mcap", "gravel", seconds, 5)
    with tempfile.TemporaryDirectory() as tmp:
        from _common import tree_path

        paths = {rev: str(tree_path(rev, Path(tmp))), "this tree": None}
        got: dict[str, list[Any]] = {k: [] for k in paths}
        for r in range(repeats):
            for name, path in paths.items():
                out = f"{tmp}/{r}_{len(got[name])}_{name == rev}.npz"
                env = dict(os.environ, OMP_NUM_THREADS="1")
                if path is not None:
                    env["PYTHONPATH"] = path
                cmd = [PY, __file__, "--per-window", f"{seconds:g}", "--cache", str(cache)]
                subprocess.run([*cmd, "--child", out], check=True, env=env)
                got[name].append(np.load(out))
        print(f"live closing push, CPU [ms], {repeats} fresh processes each, alternating:")
        for mode in ("warm", "cold"):
            line = [f"  {mode}:"]
            for name in paths:
                c = np.concatenate([d[mode] for d in got[name]])
                line.append(f"{name} p50 / p99 {np.median(c):.2f} / {np.percentile(c, 99):.2f}")
            print("   ".join(line))
        a, b = got[rev][0], got["this tree"][0]
        if a["rows"].shape != b["rows"].shape or list(a["columns"]) != list(b["columns"]):
            print(f"rows differ in shape: {a['rows'].shape} vs {b['rows'].shape}")
            return
        x, y = a["rows"], b["rows"]
        both_nan = np.isnan(x) & np.isnan(y)
        with np.errstate(invalid="ignore", divide="ignore"):
            rel = np.where(both_nan, 0.0, np.abs(x - y) / np.abs(x))
        rel[np.isnan(x) ^ np.isnan(y)] = np.inf
        worst: dict[str, tuple[float, str, float]] = {}
        for j, col in enumerate(a["columns"].tolist()):
            m = float(np.nanmax(rel[:, j], initial=0.0))
            diff = float(np.nanmax(np.where(both_nan[:, j], 0.0, np.abs(x - y)[:, j]), initial=0))
            g = _group(col)
            worst[g] = max(worst.get(g, (0.0, "", 0.0)), (m, col, diff))
        print(f"{x.shape[0]} windows; largest relative difference {rev} vs this tree by group:")
        for g, (m, col, diff) in sorted(worst.items()):
            print(f"  {g:34s} {m:.2g}" + (f" ({col}; absolute {diff:.2g})" if m > 0 else ""))


def _load() -> str:
    return " ".join(f"{x:.1f}" for x in os.getloadavg())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, default=1.0)
    ap.add_argument("--fleet", type=int, default=20)
    ap.add_argument("--fleet-seconds", type=float, default=900.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument(
        "--cache",
        default=os.environ.get(
            "TRACKSENSE_BENCH_CACHE", str(Path(tempfile.gettempdir()) / "tracksense-bench")
        ),
    )
    ap.add_argument("--per-window", type=float, default=0.0, metavar="SECONDS")
    ap.add_argument("--cold", action="store_true", help="with --per-window: cold caches")
    ap.add_argument(
        "--against", metavar="REV", help="with --per-window: side by side with git revision REV"
    )
    ap.add_argument("--child", help=argparse.SUPPRESS)
    args = ap.parse_args()
    cache = Path(args.cache)
    cache.mkdir(parents=True, exist_ok=True)
    if args.child:
        _child(cache, args.per_window, args.child)
        return
    if args.per_window > 0:
        print(f"load average {_load()}")
        if args.against:
            bench_against(cache, args.per_window, args.against, args.repeats)
        else:
            bench_per_window(cache, args.per_window, args.cold)
        print(f"load average {_load()}")
        extra = f" --against {args.against} --repeats {args.repeats}" if args.against else ""
        print(
            f"reproduce: .venv/bin/python benchmarks/bench_extract.py --per-window "
            f"{args.per_window:g}{' --cold' if args.cold else ''}{extra}"
        )
        return

    hour = bench_one_hour(cache, args.hours, args.repeats)
    print(
        f"{args.hours:g}-hour recording ({hour['file_mb']:.0f} MB, {hour['recording_s']:.0f} s "
        f"of data), one core{' (taskset -c 0)' if _has_taskset() else ''}, best of "
        f"{args.repeats}:"
    )
    print(f"  load average                       : {_load()}")
    print(
        f"  bare mcap iteration, whole process : {hour['bare_iter_s']:6.2f} s wall, "
        f"{hour['bare_cpu_s']:6.2f} s CPU, peak {hour['bare_peak_mib']:5.1f} MiB"
    )
    print(
        f"  tracksense extract, whole process  : {hour['extract_s']:6.2f} s wall, "
        f"{hour['extract_cpu_s']:6.2f} s CPU, peak {hour['extract_peak_mib']:5.1f} MiB "
        "(target <= 150)"
    )
    print(
        f"  extract speed                      : {hour['realtime_x']:6.0f}x real time "
        "(target >= 1000x)"
    )
    print(
        f"  extract / bare iteration           : {hour['extract_over_floor']:6.2f}x the floor "
        f"(wall), {hour['extract_over_floor_cpu']:.2f}x (CPU)"
    )
    fleet = bench_fleet(cache, args.fleet, args.fleet_seconds)
    print(
        f"dask.distributed LocalCluster, {fleet['recordings']} recordings of "
        f"{fleet['seconds_each']:.0f} s:"
    )
    print(f"  1 worker  : {fleet['one_worker_s']:6.2f} s")
    print(f"  2 workers : {fleet['two_workers_s']:6.2f} s")
    print(
        f"  speed-up  : {fleet['speedup']:6.2f}x (target >= 1.7x); tables identical: "
        f"{bool(fleet['identical'])}"
    )
    print(
        f"reproduce: .venv/bin/python benchmarks/bench_extract.py --hours {args.hours:g} "
        f"--fleet {args.fleet} --fleet-seconds {args.fleet_seconds:g} --repeats {args.repeats}"
    )


if __name__ == "__main__":
    main()
