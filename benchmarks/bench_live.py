"""Live classification on the simulated vehicle: compute, latency, CPU, memory, detection.

A small gbm is trained (in a child process, so its memory does not count) on a simulated
campaign; then the simulated vehicle drives a terrain schedule onto a real python-can
virtual bus and a real pty, and :class:`~tracksense.pipeline.live_runner.LiveRunner` classifies
it live with the default window and hop of the vehicle config. Printed:

- per-decision compute: classifier + temporal filter, and feature extraction per window;
- sensor-to-label latency beyond the window hop: host time of the window's last sample to
  the moment its decision is emitted;
- CPU share of one core (``time.process_time`` over wall time, whole process: it includes
  the simulator's player thread) and of the live loop's own threads (per-thread clocks);
- RSS during the live loop (VmRSS sampled every 50 ms) and the process peak (``ru_maxrss``);
- detection delay after each terrain change (first filtered decision with the new terrain,
  from the change) and per-segment accuracy after that delay (raw and filtered).

Reproduce, from the repo root (real time, 4 min)::

    .venv/bin/python benchmarks/bench_live.py

Shorter: ``--schedule asphalt:30,gravel:30,mud:30,sand:30`` or ``--speed 4``.
"""

from __future__ import annotations

import argparse
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import PLAYER_THREAD, thread_cpu

DEFAULT_SCHEDULE = "asphalt:60,gravel:60,mud:60,sand:60"


def train(out: str, runs_per_terrain: int, duration_s: float, seed: int) -> None:
    """The model file ``tracksense train --classifier gbm`` makes (temperature-scaled, with
    its out-of-distribution gate and training windowing), on the demo's campaign."""
    from tracksense.classifiers.gate import DistanceGate
    from tracksense.classifiers.persistence import save_model
    from tracksense.config import load_vehicle_config
    from tracksense.pipeline.extract import extract_files
    from tracksense.pipeline.simulate.run import simulate_campaign
    from tracksense.pipeline.train import make_classifier

    folder = Path(tempfile.mkdtemp(prefix="bench-live-"))
    runs = simulate_campaign(
        folder, runs_per_terrain=runs_per_terrain, duration_s=duration_s, seed=seed,
        workers=2, progress=False,
    )  # fmt: skip
    table = extract_files([r.path for r in runs], workers=2, progress=False).table
    table = table[table["valid"]].reset_index(drop=True)
    model = make_classifier("gbm", vehicle=load_vehicle_config())
    model.fit(table, table["label"].to_numpy())
    save_model(model, out, training_table=table, gate=DistanceGate().fit(table))
    print(f"trained gbm on {len(table)} windows of {len(runs)} runs -> {out}", file=sys.stderr)


def _rss_mb() -> float:
    """Current resident set size [MB] (Linux /proc)."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return float("nan")


def _pct(x: list[float], q: float) -> float:
    return float(np.percentile(x, q)) if x else float("nan")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--schedule", default=DEFAULT_SCHEDULE)
    ap.add_argument("--speed", type=float, default=1.0)
    ap.add_argument("--seed", type=int, default=21, help="seed of the live run")
    ap.add_argument("--model", help="existing .tsm (default: train one in a child process)")
    ap.add_argument("--runs-per-terrain", type=int, default=10)
    ap.add_argument("--train-duration", type=float, default=120.0)
    ap.add_argument(
        "--delay-seeds", type=int, default=6,
        help="more runs of the schedule (seeds after --seed) replayed offline for the delays",
    )  # fmt: skip
    ap.add_argument("--train-only", metavar="OUT", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.train_only:
        train(args.train_only, args.runs_per_terrain, args.train_duration, seed=3)
        return 0

    model_path = args.model
    if model_path is None:
        model_path = str(Path(tempfile.mkdtemp(prefix="bench-live-")) / "gbm.tsm")
        cmd = [sys.executable, __file__, "--train-only", model_path,
               "--runs-per-terrain", str(args.runs_per_terrain),
               "--train-duration", str(args.train_duration)]  # fmt: skip
        subprocess.run(cmd, check=True)

    from tracksense.config import load_vehicle_config
    from tracksense.pipeline.live import LiveSim, load_model_file, parse_schedule
    from tracksense.pipeline.live_core import LiveClassifier
    from tracksense.pipeline.live_runner import LiveRunner

    config = load_vehicle_config()
    schedule = parse_schedule(args.schedule)
    model, options = load_model_file(model_path)  # as 'tracksense live' loads it
    clf = LiveClassifier(model, config, speed=args.speed, **options)
    sim = LiveSim(config, schedule, speed=args.speed, seed=args.seed)
    runner = LiveRunner(clf, config, *sim.drivers(), speed=args.speed)
    total = sum(s for _, s in schedule)
    print(f"live run: {args.schedule} at {args.speed:g}x ({total / args.speed:.0f} s)",
          file=sys.stderr)  # fmt: skip
    rss_before_mb = _rss_mb()
    runner.start()
    cpu0, wall0 = time.process_time(), time.monotonic()
    sim.start()
    threads: dict[str, float] = {}
    rss_loop_mb = rss_before_mb
    while not sim.done:
        time.sleep(0.05)
        rss_loop_mb = max(rss_loop_mb, _rss_mb())
        # thread clocks vanish with their threads: keep the last reading of each
        threads.update(thread_cpu([*runner.threads, sim.vehicle._thread]))
    cpu1, wall1 = time.process_time(), time.monotonic()
    time.sleep(0.5)
    summary = runner.stop()
    sim.close()
    rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024

    ds = list(runner.decisions)
    win = [d for d in ds if np.isfinite(d.t_end)]
    valid = [d for d in win if d.valid]
    compute_ms = [1e3 * d.compute_s for d in valid]
    compute_cpu_ms = [1e3 * d.compute_cpu_s for d in valid]
    total_ms = [1e3 * (d.compute_s + d.features_s) for d in valid]
    latency_ms = [1e3 * d.latency_s for d in win if np.isfinite(d.latency_s)]
    wall = wall1 - wall0
    live_cpu = sum(v for k, v in threads.items() if k != PLAYER_THREAD)
    cores = 100 * (cpu1 - cpu0) / wall
    w, h = clf.extractor.window_s, clf.extractor.hop_s

    print(f"\nreproduce: .venv/bin/python benchmarks/bench_live.py "
          f"--schedule {args.schedule} --speed {args.speed:g} --seed {args.seed}")  # fmt: skip
    print(f"window {w:g} s, hop {h:g} s; {len(win)} windows ({len(valid)} classified), "
          f"{summary['out_of_distribution']} out of distribution, "
          f"{summary['stale']} stale reports, drops {summary['drops']}")  # fmt: skip
    print(f"per-decision compute, classifier + filter: p50 {_pct(compute_ms, 50):.2f} ms, "
          f"p99 {_pct(compute_ms, 99):.2f} ms (target p99 <= 2 ms)")  # fmt: skip
    print(
        f"  the same in CPU time of the classifier thread: p50 {_pct(compute_cpu_ms, 50):.2f} "
        f"ms, p99 {_pct(compute_cpu_ms, 99):.2f} ms (wall time includes GIL waits)"
    )
    print(f"per-decision compute incl. features:      p50 {_pct(total_ms, 50):.2f} ms, "
          f"p99 {_pct(total_ms, 99):.2f} ms")  # fmt: skip
    print(f"latency last sample -> label: p50 {_pct(latency_ms, 50):.1f} ms, "
          f"p99 {_pct(latency_ms, 99):.1f} ms, max {max(latency_ms, default=np.nan):.1f} ms "
          f"(target p99 <= 20 ms)")  # fmt: skip
    print(
        f"CPU: process {cores:.1f} % of one core (includes the simulator player "
        f"{100 * threads.get(PLAYER_THREAD, 0.0) / wall:.1f} %), live-loop threads "
        f"{100 * live_cpu / wall:.1f} % (target <= 10 %; at {args.speed:g}x the data rate)"
    )
    print("  per thread: " + ", ".join(f"{k} {100 * v / wall:.1f} %" for k, v in threads.items()))
    print(
        f"RSS during the live loop: max {rss_loop_mb:.0f} MB (target <= 200 MB); before it "
        f"started {rss_before_mb:.0f} MB (imports, model, the player's frames); process peak "
        f"{rss_mb:.0f} MB"
    )
    target = w + 2 * h
    print(f"detection delay target <= window + 2 hops = {target:g} s; this live run:")
    for k, (terrain, delay, acc, raw, n) in enumerate(_segments(win, schedule)):
        what = "from start" if k == 0 else "after change"
        print(f"  {terrain:8s} delay {delay:5.1f} s {what}; accuracy after it: filtered "
              f"{acc:.2f}, raw {raw:.2f} ({n} windows)")  # fmt: skip
    if args.delay_seeds > 0:
        gate = options["gate"]
        _offline_delays(model, gate, config, schedule, args.seed, args.delay_seeds, target)
    return 0


def _segments(
    win: list, schedule: list[tuple[str, float]]
) -> list[tuple[str, float, float, float, int]]:
    """Per segment: (terrain, delay [s], filtered and raw accuracy after it, windows)."""
    out = []
    start = 0.0
    for terrain, seconds in schedule:
        seg = [d for d in win if start < d.t_end <= start + seconds]
        hit = next((d for d in seg if d.label == terrain), None)
        delay = hit.t_end - start if hit is not None else float("nan")
        after = [d for d in seg if hit is not None and d.t_end >= hit.t_end]
        acc = np.mean([d.label == terrain for d in after]) if after else float("nan")
        raw = np.mean([d.raw_label == terrain for d in after]) if after else float("nan")
        out.append((terrain, delay, float(acc), float(raw), len(after)))
        start += seconds
    return out


def _offline_delays(
    model: object, gate: object, config: object, schedule: list[tuple[str, float]],
    seed: int, n: int, target: float,
) -> None:  # fmt: skip
    """The same schedule with ``n`` more seeds, through ``replay`` (equal to live, tested)."""
    from tracksense.pipeline.live import replay_recording
    from tracksense.pipeline.simulate.run import simulate_recording

    folder = Path(tempfile.mkdtemp(prefix="bench-live-delay-"))
    total = sum(s for _, s in schedule)
    per: dict[str, list[tuple[float, float]]] = {t: [] for t, _ in schedule}
    for k in range(1, n + 1):
        path = simulate_recording(config, schedule, total, folder / f"s{k}.mcap", seed=seed + k)
        ds = replay_recording(path, model, config=config, gate=gate)
        ds = [d for d in ds if np.isfinite(d.t_end)]
        for terrain, delay, acc, _raw, _n in _segments(ds, schedule):
            per[terrain].append((delay, acc))
    print(f"the same schedule, {n} more seeds ({seed + 1}..{seed + n}) replayed offline:")
    for terrain, rows in per.items():
        d = np.array([r[0] for r in rows])
        a = np.array([r[1] for r in rows])
        ok = int(np.sum(d <= target))
        print(f"  {terrain:8s} delay median {np.nanmedian(d):5.1f} s, max {np.nanmax(d):5.1f} s, "
              f"{ok}/{len(d)} within target, never detected {int(np.isnan(d).sum())}; "
              f"accuracy after it {np.nanmean(a):.2f}")  # fmt: skip

    return 0


if __name__ == "__main__":
    sys.exit(main())
