"""The live classification loop: decoded samples -> streaming windows -> filtered decisions.

:class:`LiveClassifier` is the deterministic core (no threads, no I/O): blocks of decoded
samples go into the same :class:`~tracksense.features.windows.StreamingExtractor` the offline
``extract`` runs; every finished window is classified and smoothed by a temporal filter
(:mod:`.temporal`). The classifier is a compiled runtime model
(:mod:`tracksense.classifiers.runtime`: a float vector in, log-probabilities out, no
scikit-learn or pandas in the process); a model kind it does not support (physics) runs as
its estimator on a 1-row feature table, as offline (:mod:`.live_model`).
:class:`~tracksense.pipeline.sample_blocks.SampleBlocks` turns the StreamLogger's per-sample
callbacks into small numpy blocks.

The threads that run it on the vehicle are in :mod:`.live_runner`.

Degraded modes: a stream with no sample for ``stale_periods`` of its nominal period (and at
least ``STALE_FLOOR_WALL_S`` of wall time) gives ``unknown`` with reason ``stale_imu`` or
``stale_motors`` once per hop; a window flagged invalid by the extractor gives ``unknown``
with ``invalid_window`` and is never classified.
"""

from __future__ import annotations

import copy
import math
import time
from collections import deque
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from tracksense.config import VehicleConfig
from tracksense.errors import ModelError, TracksenseError
from tracksense.features.rates import device_clock_s
from tracksense.features.table import TableSettings
from tracksense.pipeline.decision import Decision
from tracksense.pipeline.live_estimates import live_estimates
from tracksense.pipeline.model_checks import check_model, model_features, uses_context

__all__ = [
    "REASON_INVALID",
    "REASON_OK",
    "REASON_OUT_OF_DISTRIBUTION",
    "REASON_STALE_IMU",
    "REASON_STALE_MOTORS",
    "UNKNOWN",
    "LiveClassifier",
]

UNKNOWN = "unknown"
UNKNOWN_CLASS_ID = 255  # TerrainStatus.ClassId of "unknown" (see the DBC comment)
REASON_OK = "ok"
REASON_STALE_IMU = "stale_imu"
REASON_STALE_MOTORS = "stale_motors"
REASON_INVALID = "invalid_window"
REASON_OUT_OF_DISTRIBUTION = "out_of_distribution"
STREAM_IMU, STREAM_MOTORS = "imu", "motors"

DEFAULT_STALE_PERIODS = 40.0
# Wall-time jitter a stream may show before it counts as stale (serial read ticks, threads).
STALE_FLOOR_WALL_S = 0.25
PENDING_MAX = 2048  # samples of one stream held back before they go to the extractor
# Held samples go ahead this share of a Welch segment before the window end: after the end
# of the window's last but one segment (half a segment before it, 50 % overlap).
AHEAD_FRACTION = 0.4
HELD_BLOCKS = 4096  # blocks kept while waiting for the second stream's first sample
RECENT_BLOCKS = 256  # sample-time history kept for latency bookkeeping
NOT_DUE_NS = 2**63 - 1  # a due time no sample reaches (window ends not known yet)
# LiveClassifier.counts: windows closed, and what became of them; blocks dropped while held
COUNTS = ("windows", "classified", "invalid", "out_of_distribution", "stale", "held_drops")


class LiveClassifier:
    """Blocks of decoded samples in, decisions out; single-threaded, no I/O.

    Parameters
    ----------
    model : RuntimeModel or estimator
        A runtime model (:func:`~tracksense.classifiers.runtime.load_live_model`), or a
        fitted estimator, which is compiled to one when its kind allows (else it predicts
        on a 1-row DataFrame: ``classes_`` and ``predict_proba``, scikit-learn contract).
    config : VehicleConfig
        Vehicle constants, nominal rates, window settings.
    window_s, hop_s : float, optional
        Window length and hop [s]; default from ``config.features``.
    temporal : {"auto", "hmm", "physics"}
        Temporal filter (see :func:`~tracksense.classifiers.temporal.make_filter`).
    p_stay : float, optional
        Terrain persistence per hop of the HMM filter; default
        ``exp(-hop_s / config.classification.terrain_dwell_s)``.
    stale_periods : float
        A stream is stale after this many nominal sample periods without a sample.
    gate : RuntimeGate, optional
        The model file's out-of-distribution gate
        (:func:`~tracksense.classifiers.runtime.load_runtime_gate`): a valid window it
        rejects gives ``unknown`` with reason ``out_of_distribution`` and carries no
        evidence to the filter.
    trained_windowing : mapping, optional
        ``window_s`` (and ``hop_s``) the model was trained with (the ``windowing`` of its
        ``.tsm`` manifest): another window length, or another hop for a model with causal
        context features, is refused with a FeatureError naming both.
    trained_settings : TableSettings, optional
        The extraction settings of the model's training table (its ``.tsm`` manifest): a
        model whose statistics bands differ from ``config``'s is refused with a FeatureError
        naming the keys (:func:`~tracksense.features.table.statistics_mismatch`).
    speed : float
        Data seconds per wall second (simulation faster than real time); scales the wall
        floor of the stale threshold.
    t0_ns : int, optional
        Stream origin [ns]; default: the earliest first sample of the two streams.
    close_early : iterable of str
        Streams whose windows may close on their last sample before the end
        (:class:`~tracksense.features.windows.StreamingExtractor`); the live runner sets
        them from the drivers' clocks.
    """

    def __init__(
        self,
        model: Any,
        config: VehicleConfig,
        *,
        window_s: float | None = None,
        hop_s: float | None = None,
        temporal: str = "auto",
        p_stay: float | None = None,
        stale_periods: float = DEFAULT_STALE_PERIODS,
        speed: float = 1.0,
        t0_ns: int | None = None,
        trained_windowing: Mapping[str, float] | None = None,
        trained_settings: TableSettings | None = None,
        gate: Any = None,
        close_early: Iterable[str] = (),
    ) -> None:
        from tracksense.classifiers.runtime import runtime_of
        from tracksense.classifiers.temporal import physics_model_of
        from tracksense.features.windows import StreamingExtractor
        from tracksense.pipeline.live_model import WindowModel

        self.model = model
        self.runtime = runtime_of(model)
        self.config = config
        from tracksense.drivers.logger import SLEW_DIVISOR

        # the IMU's host times are its device times slewed onto the host clock (StreamLogger)
        self.extractor = StreamingExtractor(
            config,
            window_s,
            hop_s,
            close_early=close_early,
            clock_slew={STREAM_IMU: 1.0 / SLEW_DIVISOR},
        )
        self.hop_ns = int(self.extractor.hop_s * 1e9)
        self.features = model_features(self.runtime or model)
        # a model of another vehicle is named as that first, not by its first symptom
        check_model(
            self.features,
            config,
            trained_windowing,
            trained_settings,
            window_s=self.extractor.window_s,
            hop_s=self.extractor.hop_s,
        )
        self.window_model = WindowModel(model, self.runtime, self.features)
        self.classes = [str(c) for c in model.classes_]
        self.p_stay, self.kappa, self.filter = self._make_filter(temporal, p_stay)
        self._physics = None if self.runtime is not None else physics_model_of(model)
        floor = STALE_FLOOR_WALL_S * speed
        self.stale_ns = {
            STREAM_IMU: int(max(stale_periods / config.sensors.imu_rate_hz, floor) * 1e9),
            STREAM_MOTORS: int(max(stale_periods / config.sensors.motor_rate_hz, floor) * 1e9),
        }
        self.t0_ns = t0_ns
        self._held: deque[tuple[str, np.ndarray, np.ndarray, Any]] = deque(maxlen=HELD_BLOCKS)
        self._first: dict[str, int] = {}
        self.last_ns: dict[str, int] = {}
        self._since_ns: int | None = None
        self._next_stale_ns = 0
        # stale reports (ns, reason) held for time order; each says the belief one step on
        # from the windows before it, with a step for each window end the silence passed
        # and no window was decided at yet: steps not taken, since the windows the silence
        # leaves invalid step the filter, as replay steps it (it has no reports)
        self._reports: deque[tuple[int, str]] = deque()
        self._stepped_ns: int | None = None  # the end of the last window decided
        self._recent: dict[str, deque[np.ndarray]] = {
            s: deque(maxlen=RECENT_BLOCKS) for s in (STREAM_IMU, STREAM_MOTORS)
        }
        self.gate = gate
        self.counts = dict.fromkeys(COUNTS, 0)
        self.row_sink: Callable[[dict[str, Any]], None] | None = None  # every window's row
        self.last_x: np.ndarray | None = None  # the last valid window's model features
        # every block pushed (stream, host ns, data), e.g. to a live view
        self.block_sink: Callable[[str, np.ndarray, np.ndarray], None] | None = None
        streams = (STREAM_IMU, STREAM_MOTORS)
        self._pending: dict[str, list[tuple[np.ndarray, np.ndarray, Any]]] = {
            s: [] for s in streams
        }
        self._n_pending = dict.fromkeys(streams, 0)
        self._due = dict.fromkeys(streams, -math.inf)  # push once a sample reaches this [s]
        self._ahead_of = dict.fromkeys(streams, math.nan)  # the due time of the ahead push
        self._ahead_s = AHEAD_FRACTION * config.features.welch_segment_s

    def _make_filter(self, temporal: str, p_stay: float | None) -> tuple[float, float, Any]:
        """(p_stay, kappa, the temporal filter) for this windowing and vehicle."""
        from tracksense.classifiers.temporal import (
            evidence_tempering,
            make_filter,
            persistence_probability,
        )

        config = self.config
        # overlapping windows and context features share samples: count each sample once
        kappa = evidence_tempering(
            window_s=self.extractor.window_s,
            hop_s=self.extractor.hop_s,
            context_windows=config.features.context_windows if uses_context(self.features) else 0,
        )
        if p_stay is None:
            dwell = config.classification.terrain_dwell_s
            p_stay = persistence_probability(hop_s=self.extractor.hop_s, dwell_s=dwell)
        # the physics recursion needs the estimator; the HMM only the classes
        model = self.runtime or self.model
        try:
            return p_stay, kappa, make_filter(model, p_stay=p_stay, kappa=kappa, kind=temporal)
        except ValueError as exc:  # parameters the file's checks should have refused
            raise ModelError(f"the model's temporal filter cannot run: {exc}") from None

    def warm_up(self) -> None:
        """Before data arrives: synthetic windows through a throwaway extractor, and the
        gate, model and a copy of the filter on their rows and on an all-NaN row, so that
        the first window does not pay for lazy imports and first-call caches
        (:func:`~.live_warm.warm_start`)."""
        from tracksense.pipeline.live_warm import warm_start

        warm_start(self)
        self.window_model.warm_table()

    def gate_unknown(self, x: np.ndarray) -> bool:
        """The gate's verdict on one window (its one-row path when it has one)."""
        one = getattr(self.gate, "row_is_unknown", None)
        return bool(one(x)) if one is not None else bool(self.gate.is_unknown(x)[0])

    def measured_rates(self) -> tuple[float, float] | None:
        """The IMU and motor rates [Hz] measured on the streams, once both are fixed."""
        r = self.extractor.rates
        if not (r[STREAM_IMU].frozen and r[STREAM_MOTORS].frozen):
            return None
        return (r[STREAM_IMU].hz, r[STREAM_MOTORS].hz)

    # -- input -------------------------------------------------------------------------
    def push_block(
        self, stream: str, t_ns: np.ndarray, data: np.ndarray, device_ns: Any = None
    ) -> list[Decision]:
        """A block of one stream: ``t_ns`` (n,) int64 host ns; ``data`` (n, 6) for the IMU
        (ax, ay, az [m/s^2], gx, gy, gz [rad/s]) or (n, 4) for the motors (current_left,
        current_right [A], speed_left, speed_right [m/s]); ``device_ns`` the IMU samples'
        device times (n,) [ns] (-1: none), on which its rate is measured."""
        if len(t_ns) == 0:
            return []
        if self.block_sink is not None:
            self.block_sink(stream, t_ns, data)
        self.last_ns[stream] = max(self.last_ns.get(stream, 0), int(t_ns[-1]))
        self._recent[stream].append(t_ns)
        if self.t0_ns is None:
            self._first.setdefault(stream, int(t_ns[0]))
            if len(self._held) == self._held.maxlen:
                self.counts["held_drops"] += 1
            self._held.append((stream, t_ns, data, device_ns))
            if len(self._first) < 2:
                return []
            # both streams seen: the origin is the earliest first sample (as read_recording)
            self.t0_ns = min(self._first.values())
            out: list[Decision] = []
            while self._held:
                s, t, d, dev = self._held.popleft()
                out += self._push(s, (t - self.t0_ns) / 1e9, d, dev)
            return out
        return self._push(stream, (t_ns - self.t0_ns) / 1e9, data, device_ns)

    def push_seconds(
        self, stream: str, t: np.ndarray, data: np.ndarray, device_ns: Any = None
    ) -> list[Decision]:
        """A block with times in seconds from ``t0_ns`` (a recording's decoded streams;
        ``device_ns`` as in :meth:`push_block`)."""
        if self.t0_ns is None:
            raise TracksenseError("push_seconds needs t0_ns (the origin of the times)")
        if len(t) == 0:
            return []
        t_ns = self.t0_ns + np.round(np.asarray(t) * 1e9).astype(np.int64)
        self.last_ns[stream] = max(self.last_ns.get(stream, 0), int(t_ns[-1]))
        self._recent[stream].append(t_ns)
        if self.block_sink is not None:
            self.block_sink(stream, t_ns, np.asarray(data))
        return self._push(stream, np.asarray(t, float), data, device_ns)

    def _push(self, stream: str, t: np.ndarray, d: np.ndarray, dev: Any) -> list[Decision]:
        # Small blocks wait here until one reaches the next window end: a window can only
        # complete then, and the extractor merges a few large blocks faster than many small
        # ones. The rows never depend on how the data is cut (see StreamingExtractor).
        # Once a block passes AHEAD_FRACTION of a Welch segment before the end, what is held
        # goes ahead (once per window end): the extractor then transforms the window's
        # segments but its last off the close, and the closing push merges < 1 s of data.
        pending = self._pending[stream]
        pending.append((t, d, dev))
        self._n_pending[stream] += len(t)
        ex = self.extractor
        due = self._due[stream] - ex.lead_s(stream)
        if (
            t[-1] < due
            and self._n_pending[stream] < PENDING_MAX
            and not ex.measuring(stream)  # the lead is measured on the samples it has
        ):
            if t[-1] < due - self._ahead_s or self._ahead_of[stream] == due:
                return []
            self._ahead_of[stream] = due
        return self._push_pending(stream)

    def _push_pending(self, stream: str) -> list[Decision]:
        pending = self._pending[stream]
        if not pending:
            return []
        t = np.concatenate([p[0] for p in pending])
        d = np.concatenate([p[1] for p in pending])
        dev = [np.full(len(p[0]), -1) if p[2] is None else p[2] for p in pending]
        pending.clear()
        self._n_pending[stream] = 0
        tick, wall = (time.perf_counter(), time.thread_time()), time.time_ns()
        closed = (self.t0_ns or 0) + round(float(t[-1]) * 1e9)
        if stream == STREAM_IMU:
            rows = self.extractor.push_imu(t, *d.T, clock=device_clock_s(np.concatenate(dev)))
        else:
            rows = self.extractor.push_motors(t, *d.T)
        # next window end after t[-1] + lead (ends at window + k hop from the origin, t = 0);
        # after the push, which may have measured the stream's rate and interval
        W, H = self.extractor.window_s, self.extractor.hop_s
        reach = self.extractor.reach_s(stream, float(t[-1]))
        k = max(0, math.floor((reach - W) / H) + 1)
        # the first end above reach, as the extractor's floats place the ends (the division
        # rounds: a reach an ulp below an end would skip it)
        while k > 0 and W + H * (k - 1) > reach:
            k -= 1
        while W + H * k <= reach:
            k += 1
        self._due[stream] = W + H * k
        return self._decide_all(rows, tick, closed, wall) + self._release()

    def due_ns(self, stream: str) -> int:
        """Host time [ns] from which a sample of ``stream`` may complete a window (the next
        window end, less the stream's early-close lead); :data:`NOT_DUE_NS` before the
        stream origin and the first push."""
        due = self._due[stream]
        if self.t0_ns is None or not math.isfinite(due):
            return NOT_DUE_NS
        due -= self.extractor.lead_s(stream)
        return self.t0_ns + math.ceil(due * 1e9) - 1  # -1: rounding of the block times

    def finish(self) -> list[Decision]:
        """End of the data: the remaining complete windows (and held stale reports)."""
        if self.t0_ns is None:
            return self._release(final=True)
        out = self._push_pending(STREAM_IMU) + self._push_pending(STREAM_MOTORS)
        tick, wall = (time.perf_counter(), time.thread_time()), time.time_ns()
        rows = self.extractor.flush()
        return out + self._decide_all(rows, tick, 0, wall) + self._release(final=True)

    def _decide_all(
        self,
        rows: list[dict[str, Any]],
        tick: tuple[float, float],
        closed_ns: int,
        wall_ns: int,
    ) -> list[Decision]:
        """Decisions of ``rows``, computed from ``tick`` (perf_counter, thread_time) on,
        their windows closed by data up to ``closed_ns`` (host) that reached the classifier
        at ``wall_ns``."""
        if not rows:
            return []
        n = len(rows)  # extraction time per window, wall and CPU
        wall_s, cpu_s = (time.perf_counter() - tick[0]) / n, (time.thread_time() - tick[1]) / n
        out = [self._decide(r) for r in rows]
        for x in out:
            x.features_s, x.features_cpu_s = wall_s, cpu_s
            x.closed_ns, x.pushed_wall_ns = closed_ns, wall_ns
        return out

    # -- decisions ---------------------------------------------------------------------
    def _last_sample_ns(self, t_end_ns: int) -> int:
        last = 0
        for blocks in self._recent.values():
            for t in reversed(blocks):
                if t[0] < t_end_ns:
                    i = int(np.searchsorted(t, t_end_ns)) - 1
                    last = max(last, int(t[i]))
                    break
        return last

    def _belief_at(self, t_ns: int) -> np.ndarray:
        """The filter's belief one prediction step past the last window decided, and one
        more for each window end up to ``t_ns`` not decided yet (all streams silent: none
        closes), on a copy: what replay's filter holds by then, one step on."""
        passed = 0 if self._stepped_ns is None else max(0, (t_ns - self._stepped_ns) // self.hop_ns)
        scratch = copy.deepcopy(self.filter)
        for _ in range(passed):
            scratch.update(None, False)
        return scratch.update(None, False)

    def _t_of(self, t_ns: int) -> float:
        """A report's time [s from the origin]; before both streams have started, from
        the first stale check."""
        origin = self.t0_ns if self.t0_ns is not None else (self._since_ns or t_ns)
        return (t_ns - origin) / 1e9

    def _unknown(self, t_ns: int, reason: str, post: np.ndarray, **kw: Any) -> Decision:
        return Decision(
            t=self._t_of(t_ns),
            t_ns=t_ns,
            label=UNKNOWN,
            probabilities=dict(zip(self.classes, post.tolist(), strict=True)),
            valid=False,
            reason=reason,
            class_id=UNKNOWN_CLASS_ID,
            confidence=0.0,
            **kw,
        )

    def _decide(self, row: dict[str, Any]) -> Decision:
        d = self._decision(row)
        self._stepped_ns = d.t_ns
        # latency bookkeeping, after the decision's timing: the window's last sample
        d.last_sample_ns = self._last_sample_ns(d.t_ns)
        return d

    def rehearse(self, row: dict[str, Any], *, gated: bool = True) -> None:
        """A throwaway decision on ``row`` (a warm-up): the code of a window's, on a copy
        of the filter; ``gated=False``: as if the gate passed it (a synthetic window is far
        from every training window). The counts, the last window's features, the row sink,
        the gate and the origin are left as they were."""
        saved = self.filter, self.counts, self.last_x, self.row_sink, self.gate, self.t0_ns
        self.filter, self.counts = copy.deepcopy(self.filter), dict(self.counts)
        self.row_sink = None
        self.gate = self.gate if gated else None
        if self.t0_ns is None:
            self.t0_ns = 0
        try:
            d = self._decision(row)
            self._last_sample_ns(d.t_ns)
        finally:
            self.filter, self.counts, self.last_x, self.row_sink, self.gate, self.t0_ns = saved

    def model_row(self, row: dict[str, Any]) -> np.ndarray:
        """The window's features in the runtime model's order (NaN where the row has none,
        :meth:`~.live_model.WindowModel.row_vector`)."""
        return self.window_model.row_vector(row)

    def _update(self, t_end: float, proba: Any, valid: bool, X: Any = None) -> np.ndarray:
        """The filter's posterior after the window ending at ``t_end`` [s]; one that is
        not finite probabilities (a model whose state passed its checks and still computes
        NaN) is refused: it would stay NaN for the rest of the run, and NaN is not JSON."""
        post = np.asarray(self.filter.update(proba, valid, row=X), dtype=float)
        if not np.isfinite(post).all():
            raise ModelError(
                f"the model's class posterior after the window ending at {t_end:.3f} s is "
                f"{post.tolist()}, not finite probabilities: the model file is unusable"
            )
        return post

    def _decision(self, row: dict[str, Any]) -> Decision:
        assert self.t0_ns is not None
        tick, cpu = time.perf_counter(), time.thread_time()
        self.counts["windows"] += 1
        if self.row_sink is not None:
            self.row_sink(row)
        t_end = float(row["t_end"])
        t_ns = self.t0_ns + round(t_end * 1e9)
        window = {"t_start": float(row["t_start"]), "t_end": t_end}
        if not bool(row["valid"]):
            # no evidence: the filter only predicts; nothing is classified on invalid data
            self.counts["invalid"] += 1
            post = self._update(t_end, None, False)
            d = self._unknown(
                t_ns,
                REASON_INVALID,
                post,
                detail=str(row["invalid_reason"]),
                **window,
            )
            d.compute_s = time.perf_counter() - tick
            d.compute_cpu_s = time.thread_time() - cpu
            return d
        x = None
        if self.runtime is not None:
            x = self.window_model.row_vector(row)
            self.last_x = x
        if self.gate is not None:
            names = self.gate.feature_names
            if x is not None and names == self.features:
                xg = x  # the usual case: the gate reads the model's own columns
            else:
                xg = np.fromiter((row.get(c, math.nan) for c in names), float, len(names))
            if self.gate_unknown(xg):
                # far from every training window: no label, and no evidence for the filter
                self.counts["out_of_distribution"] += 1
                post = self._update(t_end, None, False)
                d = self._unknown(t_ns, REASON_OUT_OF_DISTRIBUTION, post, **window)
                d.compute_s = time.perf_counter() - tick
                d.compute_cpu_s = time.thread_time() - cpu
                return d
        proba, X = self.window_model.classify(row, x)
        post = self._update(t_end, proba, True, X).tolist()
        self.counts["classified"] += 1
        k = post.index(max(post))  # the first maximum, as np.argmax
        return Decision(
            t=t_end,
            t_ns=t_ns,
            label=self.classes[k],
            probabilities=dict(zip(self.classes, post, strict=True)),
            valid=True,
            reason=REASON_OK,
            class_id=k,
            confidence=post[k],
            raw_label=self.classes[proba.index(max(proba))],
            raw_probabilities=dict(zip(self.classes, proba, strict=True)),
            compute_s=time.perf_counter() - tick,
            compute_cpu_s=time.thread_time() - cpu,
            # after the decision's timing: physics only
            estimates=live_estimates(self._physics, self.filter, X, post),
            **window,
        )

    def check_stale(
        self, now_ns: int, arrived_ns: Mapping[str, int] | None = None
    ) -> list[Decision]:
        """A stale-stream decision when a stream is silent (at most one per hop); data that
        arrived (``arrived_ns``, per stream, as its reader saw it) on its way is not silence."""
        if self._since_ns is None:
            self._since_ns = now_ns
        arrived = arrived_ns or {}
        quiet = {
            s: now_ns - max(self.last_ns.get(s, self._since_ns), arrived.get(s, 0))
            for s in (STREAM_IMU, STREAM_MOTORS)
        }
        stale = [s for s, q in quiet.items() if q > self.stale_ns[s]]
        if not stale:
            self._next_stale_ns = 0
            return []
        every = len(stale) >= len(self.last_ns)
        if every and any(quiet[s] <= self.stale_ns[s] + self.hop_ns for s in stale):
            # every stream quiet at once, not yet for a hop past its limit: a busy machine
            # starving this process (the data in flight) is likelier than every sensor
            # failing together; nothing is closed or reported yet
            return []
        if now_ns < self._next_stale_ns:
            return []
        self._next_stale_ns = now_ns + self.hop_ns
        self.counts["stale"] += 1
        # the windows ending before now close first, without the silent stream's samples,
        # so that decisions come out in time order (a late sample is counted, not used).
        # With every stream silent (for a hop past its limit), the windows their data
        # completes close as at the end of the data, and the report goes at once: no data
        # would release it
        out = self._close_until(now_ns, stale, at_end=every)
        reason = REASON_STALE_IMU if STREAM_IMU in stale else REASON_STALE_MOTORS
        self._reports.append((now_ns, reason))
        return out + self._release(final=every)

    def _release(self, *, final: bool = False) -> list[Decision]:
        """Stale reports whose time no open window precedes: a window ending before a report
        waits only for the live stream's data in flight (the silent one is closed)."""
        next_end = self.extractor.next_window_end
        out: list[Decision] = []
        while self._reports and (
            final or not math.isfinite(next_end) or self._t_of(self._reports[0][0]) <= next_end
        ):
            t_ns, reason = self._reports.popleft()
            out.append(self._unknown(t_ns, reason, self._belief_at(t_ns)))
        return out

    def _close_until(self, now_ns: int, silent: Sequence[str], *, at_end: bool) -> list[Decision]:
        """Decisions of the windows ending by ``now_ns``, the ``silent`` streams taken as
        having no sample before it (:meth:`StreamingExtractor.advance`); ``at_end``: only
        up to each stream's last sample plus ``features.max_gap_s``, as the end of data."""
        if self.t0_ns is None:
            return []
        out = self._push_pending(STREAM_IMU) + self._push_pending(STREAM_MOTORS)
        tick, wall = (time.perf_counter(), time.thread_time()), time.time_ns()
        gap = self.extractor.config.features.max_gap_s
        rows: list[dict[str, Any]] = []
        for stream in silent:
            until = now_ns
            if at_end:
                until = min(now_ns, self.last_ns[stream] + round(gap * 1e9))
            rows += self.extractor.advance(stream, (until - self.t0_ns) / 1e9)
        return out + self._decide_all(rows, tick, now_ns, wall)

    @property
    def late_samples(self) -> int:
        """Samples left out: after their stream was closed, or not later than the last."""
        return sum(self.extractor.late.values())
