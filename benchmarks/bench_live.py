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
  from the change) and per-segment accuracy after that delay (raw and filtered);
- all of it without and with a Foxglove client connected (``live --foxglove``: a
  FoxgloveView and a real protocol client reading every channel), the two runs at the same
  time in two processes so that both see the same machine load; and what the client
  received of the decisions and decimated samples.

Reproduce, from the repo root (real time, 4 min)::

    .venv/bin/python benchmarks/bench_live.py

Shorter: ``--schedule asphalt:30,gravel:30,mud:30,sand:30`` or ``--speed 4``; one run only:
``--foxglove off`` / ``on``. ``--against REV``: the run without a client of this tree and of
git revision REV side by side (two processes at the same time, the same machine load).
``--stages``: where the sample that closes each window spends its time on the way to the
classifier (wall clocks hooked into the live classes of the runs without a client: the
serial read, the queue, the feed's decode, the block hand-over), the decision's CPU by part
(gate, model, filter, the rest) and the slowest decisions (their window, thread, parts and
any garbage-collector pass inside them); and, per window, its last sample against the
closing one (how far before the window end it is stamped, whether it came in the same
serial read: then its data waited for the UART's burst, not for the closing rule), the
simulated hardware's own lateness (the player's write or send after the sample's stamp:
load on this machine, not the live loop's) and the window path's warm-up before the data.
``--dump FILE``: each run's windows, their latency, its parts and stages, as JSON.
"""

from __future__ import annotations

import argparse
import bisect
import contextlib
import json
import math
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import PLAYER_THREAD, thread_cpu, tree_path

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


def live_run(model_path: str, args: argparse.Namespace, *, client: bool) -> dict:
    """One live run on the simulated vehicle; its figures (with ``client``: served through a
    FoxgloveView to a real protocol client reading every channel)."""
    from tracksense.config import load_vehicle_config
    from tracksense.pipeline.live import LiveSim, load_model_file, parse_schedule
    from tracksense.pipeline.live_core import LiveClassifier
    from tracksense.pipeline.live_runner import LiveRunner

    config = load_vehicle_config()
    schedule = parse_schedule(args.schedule)
    stages = StageClock() if args.stages and not client else None
    model, options = load_model_file(model_path)  # as 'tracksense live' loads it
    clf = LiveClassifier(model, config, speed=args.speed, **options)
    probe = DecisionProbe(clf) if stages is not None else None
    sim = LiveSim(config, schedule, speed=args.speed, seed=args.seed)
    view = reader = None
    sinks = []
    if client:
        view, reader = _view_and_client(model, config)
        sinks.append(view.attach(clf))
    runner = LiveRunner(clf, config, *sim.drivers(), speed=args.speed, sinks=sinks)
    rss_before_mb = _rss_mb()
    runner.start()
    cpu0, wall0 = time.process_time(), time.monotonic()
    sim.start()
    threads: dict[str, float] = {}
    rss_loop_mb = rss_before_mb
    watched = [sim.vehicle._thread] + ([view.thread] if client else [])
    while not sim.done:
        time.sleep(0.05)
        rss_loop_mb = max(rss_loop_mb, _rss_mb())
        # thread clocks vanish with their threads: keep the last reading of each
        threads.update(thread_cpu([*runner.threads, *watched]))
    cpu1, wall1 = time.process_time(), time.monotonic()
    time.sleep(0.5)
    summary = runner.stop()
    sim.close()
    delivery = _delivery(view, reader, runner) if client else {}
    rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024

    ds = list(runner.decisions)
    win = [d for d in ds if np.isfinite(d.t_end)]
    valid = [d for d in win if d.valid]
    lat = [d for d in win if np.isfinite(d.latency_s)]
    wall = wall1 - wall0
    live = [k for k in threads if k != PLAYER_THREAD]
    return {
        "windows": len(win),
        "classified": len(valid),
        "out_of_distribution": summary["out_of_distribution"],
        "stale": summary["stale"],
        "drops": summary["drops"],
        "window_s": clf.extractor.window_s,
        "hop_s": clf.extractor.hop_s,
        "compute_ms": [1e3 * d.compute_s for d in valid],
        "compute_cpu_ms": [1e3 * d.compute_cpu_s for d in valid],
        "total_ms": [1e3 * (d.compute_s + d.features_s) for d in valid],
        "features_cpu_ms": [1e3 * d.features_cpu_s for d in valid],
        "latency_ms": [1e3 * d.latency_s for d in lat],
        # what the computer adds is features + decision; the rest is waiting for the data
        # that closes the window and that data's way to the classifier (transport, decode,
        # thread hand-overs)
        "wait_ms": [1e3 * (d.latency_s - d.features_s - d.compute_s) for d in lat if d.valid],
        "data_wait_ms": [1e3 * d.wait_s for d in lat if d.valid],
        "handover_ms": [1e3 * d.handover_s for d in lat if d.valid],
        "late_samples": summary["late_samples"],
        "warmed": summary.get("warmed", 0),  # window warm-ups (trees that have them)
        "process_pct": 100 * (cpu1 - cpu0) / wall,
        "live_pct": 100 * sum(threads[k] for k in live) / wall,
        "threads_pct": {k: 100 * v / wall for k, v in threads.items()},
        "rss_loop_mb": rss_loop_mb,
        "rss_before_mb": rss_before_mb,
        "rss_peak_mb": rss_mb,
        "segments": _segments(win, schedule),
        "digest": _digest(win),
        "decisions": [(d.t_end, d.label, d.reason, d.probabilities) for d in win],
        "stages": stages.rows() if stages is not None else {},
        "closings": {k: v[0] for k, v in stages.closings.items()} if stages is not None else {},
        "per_window": _per_window(lat, stages),
        "latency_by_phase": _by_phase(_per_window(lat, stages), clf.measured_rates()),
        "decision_parts": probe.parts() if probe is not None else {},
        "slowest": probe.slowest(ds) if probe is not None else [],
        "delivery": delivery,
    }


def _by_phase(windows: list[dict[str, object]], rates: tuple[float, float] | None) -> dict:
    """Latencies [ms] of the windows whose last sample is stamped at least half an IMU
    period (measured) before the window end (its bytes came in one serial read with the
    next sample's: the UART's burst) and of the others (``--stages``)."""
    if rates is None or not windows or S_LAST_END not in windows[0]:
        return {}
    half_ms = 0.5e3 / rates[0]
    out: dict[str, list[float]] = {"burst": [], "end": []}
    for w in windows:
        out["burst" if w.get(S_LAST_END, 0.0) >= half_ms else "end"].append(w["latency"])
    return out


def _digest(win: list) -> str:
    """A digest of the windows' labels (end, label, reason): the same in two runs that
    labelled alike. Not their probabilities: a live run's IMU host times follow its own
    read delays (the logger's alignment), so two processes' features differ in their last
    digits; equality to the bit is tested on replays."""
    import hashlib

    text = json.dumps([(d.t_end, d.label, d.reason) for d in win])
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def _per_window(lat: list, stages: StageClock | None) -> list[dict[str, object]]:
    """Each valid window's latency and its parts [ms], with its stages (``--dump``)."""
    at = {w["t_end"]: w for w in stages.per_window} if stages is not None else {}
    out = []
    for d in lat:
        if not d.valid:
            continue
        w = {"t_end": d.t_end, "latency": 1e3 * d.latency_s, "data wait": 1e3 * d.wait_s,
             "handover": 1e3 * d.handover_s, "features wall": 1e3 * d.features_s,
             "features cpu": 1e3 * d.features_cpu_s, "decision wall": 1e3 * d.compute_s,
             "decision cpu": 1e3 * d.compute_cpu_s}  # fmt: skip
        out.append({**w, **at.get(d.t_end, {})})
    return out


# the stages of a window's closing sample (--stages), in their order
S_READ = "imu: sample stamp -> its serial read (UART bursts)"
S_QUEUED = "imu: serial read -> queued"
S_WRITE = "imu: sample stamp -> the simulator writes its bytes (of the read)"
S_READ_START = "imu: the simulator's write -> the read call that got it starts"
S_SEND = "motors: sample stamp -> the simulator sends its frame"
S_CAN = "motors: sample stamp -> its frame queued (bus, reader)"
S_DECODED = "queued -> decoded (the feed's pass)"
S_BLOCK = "decoded -> block for the classifier"
S_TAKEN = "block -> the classifier takes it"
S_MERGED = "classifier: held samples merged"
S_SENT = "after the decision: sent out"
# the window's last sample (the latency's start): how far before the window end it is
# stamped, and when its own data came (an IMU sample read with the closing one waited for
# the UART's burst, not for the closing rule)
S_LAST_END = "window's last sample: stamp -> window end (data time)"
S_LAST_READ = "window's last sample: stamp -> its data queued"
# ... the closing data's arrival after it (wall: what a closing rule could still save)
S_WALL_WAIT = "window's last sample queued -> the closing data queued (wall)"
S_WARM = "the window path's warm-up end -> the closing data queued"
STAGES = (S_WRITE, S_READ_START, S_READ, S_QUEUED, S_SEND, S_CAN, S_DECODED, S_BLOCK,
          S_TAKEN, S_MERGED, S_SENT, S_LAST_END, S_LAST_READ, S_WALL_WAIT, S_WARM)  # fmt: skip
# per window (counts): the stream of its last sample and of the closing one, and whether
# the two came in one serial read or CAN frame
CLOSINGS = ("last imu", "last motors", "closed by imu", "closed by motors",
            "last and closing sample in one read", "closed on the last sample",
            "warm-up still running when the data came")  # fmt: skip


class StageClock:
    """Wall clock (``time.time_ns``) of each sample on its way to the classifier, hooked
    into the live classes of this process (``--stages``): the queue put of each raw item,
    the decode of each sample, each block handed to the classifier, each block it takes."""

    def __init__(self) -> None:
        from tracksense.drivers import engine, logger
        from tracksense.pipeline import live_runner, sample_blocks

        self.queued: dict[tuple[str, int], int] = {}  # (source, item t_ns) -> put
        self.decoded: dict[tuple[str, int], tuple[int, int]] = {}  # -> (item t_ns, start)
        self.blocks: list[tuple[str, int, int, int]] = []  # stream, first, last t_ns, wall
        self.taken: list[tuple[str, int, int, int]] = []
        now, clock = time.time_ns, self

        def hook(cls: type, name: str, wrap: object) -> None:
            setattr(cls, name, wrap(getattr(cls, name)))

        def put(f):
            def inner(src, item):
                queued = f(src, item)
                clock.queued[(src.name, queued.t_ns)] = now()
                return queued

            return inner

        # the item being decoded (its t_ns, the decode's start), for the samples it gives
        # (SampleBlocks gets them inside the decode: a window may close in there)
        self.current = (0, 0)

        def decode(f):
            def inner(lg, item):
                clock.current = (item.t_ns, now())
                return f(lg, item)

            return inner

        def sample(stream: str):
            def wrap(f):
                def inner(blocks, x):
                    clock.decoded[(stream, x.t_ns)] = clock.current
                    return f(blocks, x)

                return inner

            return wrap

        def block(into: list):
            def wrap(f):
                def inner(runner, *a, **kw):
                    stream, t_ns = (a[0][0], a[0][1]) if len(a) == 1 else (a[0], a[1])
                    into.append((stream, int(t_ns[0]), int(t_ns[-1]), now()))
                    return f(runner, *a, **kw)

                return inner

            return wrap

        hook(engine.Source, "put", put)
        hook(logger.StreamLogger, "on_serial_chunk", decode)
        hook(logger.StreamLogger, "on_can_frame", decode)
        hook(sample_blocks.SampleBlocks, "on_imu", sample("imu"))
        hook(sample_blocks.SampleBlocks, "on_motor", sample("motors"))

        def emit(f):
            def inner(runner, decisions, **kw):
                ds = list(decisions)
                f(runner, ds, **kw)
                for d in ds:
                    clock.add(d)

            return inner

        self.warmups: list[tuple[int, int]] = []  # (start, end) wall ns of each warm-up

        def warm(f):
            def inner(warmer, *a, **kw):
                start = now()
                try:
                    return f(warmer, *a, **kw)
                finally:
                    clock.warmups.append((start, now()))

            return inner

        # the simulator's writes of IMU bytes (wall): its own lateness on a busy machine is
        # the simulated hardware's, not the live loop's
        self.writes: list[int] = []

        def write(f):
            def inner(vehicle, data):
                clock.writes.append(now())
                return f(vehicle, data)

            return inner

        from tracksense.pipeline.simulate import hardware

        hook(hardware.VirtualVehicle, "_write_imu", write)
        self.reads: list[int] = []  # each serial read's start (wall): was the reader waiting?

        def read(f):
            def inner(driver, *a, **kw):
                clock.reads.append(now())
                return f(driver, *a, **kw)

            return inner

        from tracksense.drivers.serial_imu import XsensImuDriver

        hook(XsensImuDriver, "_read", read)
        self.sends: dict[int, int] = {}  # CAN frames the simulator sent: stamp [us] -> wall

        def send(f):
            def inner(bus, msg, *a, **kw):
                if msg.timestamp:
                    clock.sends[round(msg.timestamp * 1e6)] = now()
                return f(bus, msg, *a, **kw)

            return inner

        from can.interfaces.virtual import VirtualBus

        hook(VirtualBus, "send", send)
        with contextlib.suppress(ImportError):  # trees without window warm-ups
            from tracksense.pipeline import live_warm

            hook(live_warm.WindowWarmer, "run", warm)
        hook(live_runner.LiveRunner, "_put_block", block(self.blocks))
        hook(live_runner.LiveRunner, "_push_block", block(self.taken))
        hook(live_runner.LiveRunner, "_emit", emit)
        self.out: dict[str, list[float]] = {}
        self.closings: dict[str, list[int]] = {}
        self.per_window: list[dict[str, object]] = []  # each window's stages (--dump)

    @staticmethod
    def _at(rows: list[tuple[str, int, int, int]], stream: str, t_ns: int) -> int | None:
        return next((w for s, a, b, w in rows if s == stream and a <= t_ns <= b), None)

    def add(self, d: object) -> None:
        """A decision sent out: its closing sample's stages [ms] (valid windows with a
        latency); then what is older than its window is forgotten (bounded memory)."""
        if not (d.valid and d.closed_ns and math.isfinite(d.latency_s)):
            return
        stream = "imu" if ("imu", d.closed_ns) in self.decoded else "motors"
        got = self.decoded.get((stream, d.closed_ns))
        item_ns, decode = got if got is not None else (0, 0)
        put = self.queued.get(("imu" if stream == "imu" else "can", item_ns))
        block = self._at(self.blocks, stream, d.closed_ns)
        taken = self._at(self.taken, stream, d.closed_ns)
        if got is not None and put is not None and block is not None and taken is not None:
            w = {"t_end": d.t_end, "closed by": stream}
            self.per_window.append(w)

            def add(key: str, ns: float) -> None:
                self.out.setdefault(key, []).append(ns / 1e6)
                w[key] = ns / 1e6

            if stream == "imu":  # the serial read's host time: the UART's bursts
                add(S_READ, item_ns - d.closed_ns)
                i = bisect.bisect_right(self.writes, item_ns) - 1
                if i >= 0:
                    add(S_WRITE, self.writes[i] - d.closed_ns)
                    j = bisect.bisect_right(self.reads, item_ns) - 1  # the read that got it
                    if j >= 0:
                        add(S_READ_START, self.reads[j] - self.writes[i])
                add(S_QUEUED, put - item_ns)
            else:  # CAN frames carry their send time
                add(S_CAN, put - d.closed_ns)
                sent = self.sends.get(round(d.closed_ns / 1e3))
                if sent is not None:
                    add(S_SEND, sent - d.closed_ns)
            add(S_DECODED, decode - put)
            add(S_BLOCK, block - decode)
            add(S_TAKEN, taken - block)
            add(S_MERGED, d.pushed_wall_ns - taken)
            rest = 1e9 * (d.latency_s - d.wait_s - d.features_s - d.compute_s)
            add(S_SENT, rest - (d.pushed_wall_ns - d.closed_ns))
            self._closing(d, stream, item_ns, put, add)
        # other threads add entries meanwhile: list() copies the keys at once (iterating
        # the dict itself may see it grow); the block lists stay (one entry a block)
        old = d.closed_ns - 2_000_000_000
        for k in [k for k in list(self.sends) if k < old // 1000]:
            self.sends.pop(k, None)
        for m in (self.queued, self.decoded):
            for k in list(m):
                if k[1] < old:
                    m.pop(k, None)

    def _closing(self, d: object, stream: str, item_ns: int, put: int, add: object) -> None:
        """The window's last sample against the closing one (:data:`CLOSINGS`); the
        warm-up before the closing data came."""
        warm = [w for w in self.warmups if w[0] < put]
        if warm:
            add(S_WARM, put - warm[-1][1])
            if warm[-1][1] > put:
                self.closings.setdefault("warm-up still running when the data came", [0])[0] += 1
        last = d.last_sample_ns
        last_stream = "imu" if ("imu", last) in self.decoded else "motors"
        got = self.decoded.get((last_stream, last))
        count = self.closings.setdefault
        count(f"last {last_stream}", [0])[0] += 1
        count(f"closed by {stream}", [0])[0] += 1
        if last == d.closed_ns:
            count("closed on the last sample", [0])[0] += 1
        add(S_LAST_END, d.t_ns - last)
        if got is None:
            return
        if last_stream == stream and got[0] == item_ns:
            count("last and closing sample in one read", [0])[0] += 1
        last_put = self.queued.get(("imu" if last_stream == "imu" else "can", got[0]))
        if last_put is not None:
            add(S_LAST_READ, last_put - last)
            add(S_WALL_WAIT, max(0, put - last_put))

    def rows(self) -> dict[str, list[float]]:
        """Per stage, the values [ms] of the windows sent out, in the stages' order."""
        return {k: self.out[k] for k in STAGES if k in self.out}


class DecisionProbe:
    """Per valid window (``--stages``): the CPU of the decision's parts (gate, model,
    filter, the rest: row, bookkeeping, the decision record), the thread it ran on and the
    garbage-collector passes that started inside it; which window sets the p99.

    Timers wrap the classifier instance's calls (each costs ~1 us of the decision's CPU)."""

    PARTS = ("gate", "model", "filter")

    def __init__(self, clf: object) -> None:
        import gc
        import threading

        self.rows: list[dict] = []
        self._cur: dict[str, float] = {}
        self._inside: int | None = None  # the thread in a decision
        self._gcs: list[int] = []  # generations of the passes inside decisions
        probe = self

        def timed(obj: object, name: str, key: str) -> None:
            f = getattr(obj, name, None)
            if f is None:
                return

            def inner(*a, **kw):
                t = time.thread_time()
                try:
                    return f(*a, **kw)
                finally:
                    probe._cur[key] = probe._cur.get(key, 0.0) + time.thread_time() - t

            setattr(obj, name, inner)

        timed(clf, "gate_unknown", "gate")
        if clf.runtime is not None:
            timed(clf.runtime, "log_proba_row", "model")
        timed(clf.filter, "update", "filter")
        decide = clf._decide

        def decided(row):
            probe._cur.clear()
            probe._inside, n = threading.get_ident(), len(probe._gcs)
            try:
                d = decide(row)
            finally:
                probe._inside = None
            if d.valid:
                parts = {k: 1e3 * v for k, v in probe._cur.items()}
                probe.rows.append({
                    "t_end": d.t_end, "cpu_ms": 1e3 * d.compute_cpu_s,
                    "thread": threading.current_thread().name, "gc": probe._gcs[n:],
                    **parts, "rest": 1e3 * d.compute_cpu_s - sum(parts.values()),
                })  # fmt: skip
            return d

        clf._decide = decided

        def on_gc(phase: str, info: dict) -> None:
            if phase == "start" and probe._inside == threading.get_ident():
                probe._gcs.append(int(info["generation"]))

        gc.callbacks.append(on_gc)

    def parts(self) -> dict[str, list[float]]:
        """Per part, its CPU [ms] in each valid window."""
        return {k: [r.get(k, 0.0) for r in self.rows] for k in (*self.PARTS, "rest")}

    def slowest(self, decisions: list, n: int = 3) -> list[dict]:
        """The ``n`` valid windows of most decision CPU, with their features' CPU."""
        features = {d.t_end: 1e3 * d.features_cpu_s for d in decisions if d.valid}
        rows = sorted(self.rows, key=lambda r: -r["cpu_ms"])[:n]
        return [{**r, "features_ms": features.get(r["t_end"], math.nan)} for r in rows]


def _view_and_client(model: object, config: object) -> tuple:
    """A FoxgloveView on a free local port and a protocol client subscribed to it, in its own
    process (as a browser is: its memory and CPU are not the live process's)."""
    from tracksense.features.table import FEATURE_COLUMNS
    from tracksense.pipeline.foxglove_view import FoxgloveView

    view = FoxgloveView(
        "127.0.0.1", 0, classes=model.classes_, feature_names=FEATURE_COLUMNS,
        welch_segment_s=config.features.welch_segment_s,
    ).start()  # fmt: skip
    script = Path(__file__).resolve().parents[1] / "tests" / "foxglove_client.py"
    proc = subprocess.Popen(
        [sys.executable, str(script), f"ws://127.0.0.1:{view.port}"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    proc.stderr.readline()  # "subscribed"
    return view, proc


def _delivery(view: object, client: subprocess.Popen, runner: object) -> dict:
    """What the client received against what the loop decided and the view published."""
    from tracksense.pipeline.foxglove_view import TOPICS

    out = view.stop()  # publishes what is queued, then closes the connection
    got, _ = client.communicate("")  # the client stops and says what it received
    received = json.loads(got)
    counts = received["counts"]
    return {
        "decisions": len(runner.decisions),
        "published": out["published"],
        "received": {k: counts.get(t, 0) for k, t in TOPICS.items()},
        "view_drops": out["drops"],
        "errors": out["errors"] + ([received["error"]] if received["error"] else []),
    }


def _run_children(
    model_path: str, args: argparse.Namespace, modes: list[str], against: Path | None = None
) -> dict:
    """The runs of ``modes`` at the same time, each in its own process: side by side on a
    machine whose load changes minute to minute. With ``against`` (a tree's import path),
    the run without a client of that tree too, under the key ``"base"``."""
    import os

    model_path = str(Path(model_path).resolve())
    cmd = [sys.executable, __file__, "--model", model_path, "--schedule", args.schedule,
           "--speed", str(args.speed), "--seed", str(args.seed)]  # fmt: skip
    cmd += ["--stages"] if args.stages else []
    runs = [(m, m, None, None) for m in modes]
    if against is not None:
        # run outside the repository: a `python -c` grandchild (the simulated vehicle) puts
        # its working folder first on sys.path, where this tree's tracksense/ would shadow
        # the other tree's on PYTHONPATH
        env = dict(os.environ, PYTHONPATH=str(against))
        runs.insert(0, ("base", "off", env, str(against)))
    procs = {
        key: subprocess.Popen([*cmd, "--child", mode], stdout=subprocess.PIPE, env=env, cwd=cwd)
        for key, mode, env, cwd in runs
    }
    out = {}
    for key, proc in procs.items():
        stdout, _ = proc.communicate()
        if proc.returncode != 0:
            raise SystemExit(f"the {key} run failed")
        out[key] = json.loads(stdout)
    return out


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
    ap.add_argument(
        "--foxglove", choices=("both", "off", "on"), default="both",
        help="runs without and with a Foxglove client connected (both: side by side)",
    )  # fmt: skip
    ap.add_argument(
        "--stages", action="store_true",
        help="time stamps of each window's closing sample on its way (the run without a client)",
    )  # fmt: skip
    ap.add_argument(
        "--against", metavar="REV",
        help="the run without a client of git revision REV (or of the tracksense import "
        "path in folder REV) beside this tree's (--foxglove off)",
    )  # fmt: skip
    ap.add_argument(
        "--dump", metavar="JSON",
        help="write each run's windows (latency and its parts, with --stages their stages) "
        "to this file",
    )  # fmt: skip
    ap.add_argument("--train-only", metavar="OUT", help=argparse.SUPPRESS)
    ap.add_argument("--child", choices=("off", "on"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.train_only:
        train(args.train_only, args.runs_per_terrain, args.train_duration, seed=3)
        return 0
    if args.child:
        print(json.dumps(live_run(args.model, args, client=args.child == "on")))
        return 0

    model_path = args.model
    if model_path is None:
        model_path = str(Path(tempfile.mkdtemp(prefix="bench-live-")) / "gbm.tsm")
        cmd = [sys.executable, __file__, "--train-only", model_path,
               "--runs-per-terrain", str(args.runs_per_terrain),
               "--train-duration", str(args.train_duration)]  # fmt: skip
        subprocess.run(cmd, check=True)
    modes = ["off", "on"] if args.foxglove == "both" else [args.foxglove]
    if args.against:
        modes = ["off"]
    total = sum(float(p.split(":")[1]) for p in args.schedule.split(","))
    what = f"{args.against} and this tree" if args.against else f"client {' and '.join(modes)}"
    print(f"live run: {args.schedule} at {args.speed:g}x ({total / args.speed:.0f} s), "
          f"{what} side by side", file=sys.stderr)  # fmt: skip
    load0 = _load()
    with tempfile.TemporaryDirectory() as tmp:
        base = None
        if args.against:  # a folder: an import path as tree_path makes (a patched tree)
            base = Path(args.against)
            base = base if base.is_dir() else tree_path(args.against, Path(tmp))
        runs = _run_children(model_path, args, modes, base)
    if args.dump:
        Path(args.dump).write_text(json.dumps({k: r["per_window"] for k, r in runs.items()}))
        decided = {k: r.get("decisions", []) for k, r in runs.items()}
        Path(args.dump).with_suffix(".decisions.json").write_text(json.dumps(decided))
    extra = f" --against {args.against}" if args.against else f" --foxglove {args.foxglove}"
    print(f"\nreproduce: .venv/bin/python benchmarks/bench_live.py --schedule {args.schedule} "
          f"--speed {args.speed:g} --seed {args.seed}{extra}"
          f"{' --stages' if args.stages else ''}")  # fmt: skip
    print(f"uptime load average at the start: {load0}, at the end: {_load()}")
    _print_runs(runs, args.speed, args.against or "")
    first = next(iter(runs.values()))
    target = first["window_s"] + 2 * first["hop_s"]
    if args.delay_seeds > 0:
        from tracksense.config import load_vehicle_config
        from tracksense.pipeline.live import load_model_file, parse_schedule

        model, options = load_model_file(model_path)
        schedule = parse_schedule(args.schedule)
        _offline_delays(
            model, options["gate"], load_vehicle_config(), schedule, args.seed,
            args.delay_seeds, target,
        )  # fmt: skip
    return 0


def _load() -> str:
    with open("/proc/loadavg") as f:
        return " ".join(f.read().split()[:3])


def _print_runs(runs: dict, speed: float, against: str = "") -> None:
    """The figures of each run side by side: without a client, with one (or the tree of
    ``against`` without one), and the change."""
    names = {"off": "this tree" if against else "no client", "on": "Foxglove client"}
    names["base"] = Path(against).name[:8]
    cols = list(runs)
    r0 = runs[cols[0]]
    print(f"window {r0['window_s']:g} s, hop {r0['hop_s']:g} s")

    def row(label: str, fmt, target: str = "", delta: bool = True) -> None:
        vals = [fmt(runs[c]) for c in cols]
        cells = [f"{v:8.2f}" if isinstance(v, float) else f"{v!s:>8}" for v in vals]
        if delta and len(cols) == 2 and all(isinstance(v, float) for v in vals):
            cells.append(f"{vals[1] - vals[0]:+8.2f}")
        print(f"  {label:<64}" + "  ".join(cells) + (f"   ({target})" if target else ""))

    head = [names[c] for c in cols] + (["change"] if len(cols) == 2 else [])
    print(f"  {'':<64}" + "  ".join(f"{h:>8}" for h in head))
    row("windows (classified)", lambda r: f"{r['windows']} ({r['classified']})", delta=False)
    row("out of distribution / stale reports",
        lambda r: f"{r['out_of_distribution']} / {r['stale']}", delta=False)  # fmt: skip
    row("drops (can, imu, blocks, outbox)",
        lambda r: ",".join(str(v) for v in r["drops"].values()), delta=False)  # fmt: skip
    row("late samples left out (live != offline where > 0)", lambda r: r["late_samples"],
        delta=False)  # fmt: skip
    row("digest of the labels (window end, label, reason)",
        lambda r: r.get("digest", "-"), delta=False)  # fmt: skip
    row("window path warm-ups before the window end", lambda r: r.get("warmed", 0), delta=False)
    for key, what, target in (
        ("compute_ms", "decision compute (gate+classifier+filter) wall ms", "target p99 <= 1"),
        ("compute_cpu_ms", "  the same, CPU time of the classifier thread, ms", ""),
        ("total_ms", "  with the window's feature extraction, wall ms", ""),
        ("features_cpu_ms", "  feature extraction alone, CPU time of that thread, ms", ""),
        ("latency_ms", "latency last sample -> label beyond the hop, ms", "target p99 <= 10"),
        ("wait_ms", "  of it outside features + decision (data wait, hand-overs)", ""),
        ("data_wait_ms", "    waiting for the data that closes the window (data time)", ""),
        ("handover_ms", "    that data's stamp -> classifier (transport, decode, queues)", ""),
    ):
        for q in (50, 99):
            row(f"{what}, p{q}", lambda r, k=key, q=q: _pct(r[k], q), target if q == 99 else "")
    # the latency of the windows whose last sample came in one UART burst with the next
    # sample's (stamped half an IMU period or more before the end), and of the others
    for key, what in (("burst", "last sample >= T/2 before the end"),
                      ("end", "last sample < T/2 before the end")):  # fmt: skip
        n = "/".join(str(len(runs[c].get("latency_by_phase", {}).get(key, []))) for c in cols)
        for q in (50, 99):
            row(f"    latency of the windows whose {what} ({n}), p{q}",
                lambda r, k=key, q=q: _pct(r.get("latency_by_phase", {}).get(k, []), q),
            )  # fmt: skip
    for key in r0["stages"]:
        for q in (50, 99):
            row(f"    {key}, p{q}", lambda r, k=key, q=q: _pct(r["stages"].get(k, []), q))
    for c in cols:
        if runs[c].get("closings"):
            got = runs[c]["closings"]
            counts = ", ".join(f"{k} {got.get(k, 0)}" for k in CLOSINGS)
            print(f"    windows, {names[c]}: {counts}")
    for key in r0.get("decision_parts", {}):
        for q in (50, 99):
            row(f"    decision part: {key}, CPU ms, p{q}",
                lambda r, k=key, q=q: _pct(r.get("decision_parts", {}).get(k, []), q))  # fmt: skip
    for c in cols:
        for w in runs[c].get("slowest", []):
            parts = ", ".join(f"{k} {w[k]:.3f}" for k in (*DecisionProbe.PARTS, "rest") if k in w)
            print(f"    slowest decision, {names[c]}: t_end {w['t_end']:g} s, {w['cpu_ms']:.3f} "
                  f"ms CPU ({parts}) on {w['thread']}, gc passes inside {w['gc'] or 'none'}; "
                  f"its features {w['features_ms']:.2f} ms CPU")  # fmt: skip
    row("CPU, live-loop threads, % of one core", lambda r: r["live_pct"],
        f"target <= 5 %; at {speed:g}x the data rate")  # fmt: skip
    row("CPU, whole process (with the simulator's player)",
        lambda r: r["process_pct"])  # fmt: skip
    for c in cols:
        per = ", ".join(f"{k} {v:.1f} %" for k, v in runs[c]["threads_pct"].items())
        print(f"    per thread, {names[c]}: {per}")
    row("RSS during the loop, max MB", lambda r: r["rss_loop_mb"], "target <= 200")
    if "on" in runs:
        d = runs["on"]["delivery"]
        got, pub = d["received"], d["published"]
        share = 100 * (got["imu"] + got["motors"]) / max(1, pub["imu"] + pub["motors"])
        print(
            f"  client delivery: {got['decision']} of {d['decisions']} decisions received; "
            f"decimated imu {got['imu']} / {pub['imu']}, motors {got['motors']} / "
            f"{pub['motors']} published ({share:.2f} %, target >= 99 %); features "
            f"{got['features']}, spectra {got['imu_spectrum']}, log {got['log']}; "
            f"view drops {d['view_drops']}; errors {d['errors'] or 'none'}"
        )
    target = r0["window_s"] + 2 * r0["hop_s"]
    print(f"detection delay target <= window + 2 hops = {target:g} s; run without a client:")
    for k, (terrain, delay, acc, raw, n) in enumerate(r0["segments"]):
        what = "from start" if k == 0 else "after change"
        print(f"  {terrain:8s} delay {delay:5.1f} s {what}; accuracy after it: filtered "
              f"{acc:.2f}, raw {raw:.2f} ({n} windows)")  # fmt: skip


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
    from tracksense.pipeline.replay import replay_recording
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
