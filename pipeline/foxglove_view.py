"""The live loop in Foxglove: decisions, features and decoded streams over foxglove-sdk's
WebSocket server (``live --foxglove`` / ``replay --realtime --foxglove``).

The classifier thread only hands references over (:meth:`FoxgloveView.on_block`,
:meth:`~FoxgloveView.on_row`, :meth:`~FoxgloveView.on_decision`) into one bounded queue that
drops and counts when full; this module's own thread decimates, computes the per-window
spectrum, encodes and publishes. The SDK keeps a bounded backlog per client and drops the
oldest messages of a client that stops reading, so a stalled browser costs neither memory
nor decision time.

Channels (JSON with a JSON schema each, or foxglove's well-known ``foxglove.Log``); every
message's log time and ``timestamp`` are on the recording's clock (host ns of the data):

- ``/tracksense/decision``: label, filtered and raw probabilities, reason, validity, window;
- ``/tracksense/terrain``: the decided terrain and its class id (a state-transitions panel);
- ``/tracksense/features``: the window's feature row (currents, equivalent track and its
  variance, harmonic frequencies and levels, mu_r, ...), at the window end, with the
  physics bank's physical estimates (``estimates``: mu_r, c, phi, k, drawbar-pull margin,
  each with its sigma) when it is the classifier;
- ``/tracksense/motors``, ``/tracksense/imu``: decoded streams, means over 1/50 s bins;
- ``/tracksense/imu_spectrum``: the Welch PSD of the window's specific force per axis
  (frequency and dB arrays: plot one against the other);
- ``/tracksense/log``: stale, out-of-distribution and invalid-window reports.
"""

from __future__ import annotations

import argparse
import math
import queue
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from tracksense.errors import TracksenseError
from tracksense.inputs import plain_int

__all__ = [
    "DEFAULT_HOST",
    "TOPICS",
    "FoxgloveView",
    "foxglove_address",
    "serve_line",
]

DEFAULT_HOST = "127.0.0.1"
QUEUE_SIZE = 4096  # items between the classifier thread and the publisher
DECIMATED_HZ = 50.0  # decoded streams as a browser keeps up with them
SPECTRUM_HISTORY_S = 30.0  # IMU samples kept for the per-window spectrum (>= a window)
GET_TIMEOUT_S = 0.1
LINGER_S = 0.5  # at stop, time for the last messages to reach the clients
TOPIC_PREFIX = "/tracksense"
TOPICS = {
    k: f"{TOPIC_PREFIX}/{k}"
    for k in ("decision", "terrain", "features", "motors", "imu", "imu_spectrum", "log")
}
IMU_FIELDS = ("acc_x", "acc_y", "acc_z", "gyro_x", "gyro_y", "gyro_z")
MOTOR_FIELDS = ("current_left", "current_right", "track_speed_left", "track_speed_right")
_END = object()


def foxglove_address(text: str) -> tuple[str, int]:
    """``[HOST:]PORT`` -> (host, port); the host defaults to 127.0.0.1 (argparse type)."""
    host, sep, port = text.rpartition(":")
    if not sep:
        host = DEFAULT_HOST
    host = host.strip("[]") or DEFAULT_HOST
    try:
        number = plain_int(port)  # ASCII digits: not int()'s fullwidth or 1_0
    except ValueError:
        number = -1
    if not 0 <= number <= 65535:
        raise argparse.ArgumentTypeError(f"{text!r}: expected [HOST:]PORT, PORT 0-65535")
    return host, number


def _stamp(t_ns: int) -> dict[str, int]:
    return {"sec": int(t_ns // 1_000_000_000), "nsec": int(t_ns % 1_000_000_000)}


def _number(x: Any) -> float | None:
    """A JSON number, or null for NaN / inf (JSON has neither)."""
    try:
        v = float(x)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


_TIME = {
    "type": "object",
    "title": "time",
    "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}},
}
_NUM = {"type": ["number", "null"]}


def _estimates_schema() -> dict[str, Any]:
    from tracksense.classifiers.physics_estimates import ESTIMATE_COLUMNS

    values = {q: _NUM for c in ESTIMATE_COLUMNS for q in (c, f"{c}_sigma")}
    return {
        "type": "object",
        "description": "the physics bank's physical estimates of the window under the "
        "filter's hypothesis posterior (absent for other classifiers)",
        "properties": {
            **values,
            "p_rigid": _NUM,
            "hypothesis": {"type": "string"},
            # mu_r measured in the window, or the hypotheses' prediction where it was not
            "mu_r_source": {"type": "string", "enum": ["measured", "model"]},
        },
    }


def _schemas(classes: Sequence[str], feature_names: Sequence[str]) -> dict[str, dict[str, Any]]:
    probs = {"type": "object", "properties": {c: _NUM for c in classes}}
    # the same as an array of {label, value}: one plot line per class, for any model
    pair = {"label": {"type": "string"}, "value": _NUM}
    pairs = {"type": "array", "items": {"type": "object", "properties": pair}}
    axes = {f: {"type": "array", "items": _NUM} for f in ("acc_x_db", "acc_y_db", "acc_z_db")}
    return {
        "decision": {
            "title": "tracksense.Decision",
            "type": "object",
            "description": "One decision of the live loop (a window, or a stale report)",
            "properties": {
                "timestamp": _TIME,
                "t": {"type": "number", "description": "s from the stream origin"},
                "label": {"type": "string"},
                "class_id": {"type": "integer", "description": "255: unknown"},
                "valid": {"type": "boolean"},
                "reason": {"type": "string"},
                "detail": {"type": "string"},
                "confidence": {"type": "number"},
                "probabilities": {**probs, "description": "after the temporal filter"},
                "raw_label": {"type": "string"},
                "raw_probabilities": {**probs, "description": "the classifier's own"},
                "filtered": {**pairs, "description": "probabilities as label/value pairs"},
                "raw": {**pairs, "description": "raw_probabilities as label/value pairs"},
                "window_start": _NUM,
                "window_end": _NUM,
            },
        },
        "terrain": {
            "title": "tracksense.TerrainState",
            "type": "object",
            "properties": {
                "timestamp": _TIME,
                "label": {"type": "string"},
                "class_id": {"type": "integer"},
                "valid": {"type": "boolean"},
                "reason": {"type": "string"},
            },
        },
        "features": {
            "title": "tracksense.WindowFeatures",
            "type": "object",
            "properties": {
                "timestamp": _TIME,
                "window_start": _NUM,
                "window_end": _NUM,
                "valid": {"type": "boolean"},
                "invalid_reason": {"type": "string"},
                **{n: _NUM for n in feature_names},
                "estimates": _estimates_schema(),
            },
        },
        "motors": {
            "title": "tracksense.MotorsDecimated",
            "type": "object",
            "description": f"Mean over 1/{DECIMATED_HZ:g} s: currents [A], speeds [m/s]",
            "properties": {"timestamp": _TIME, **{f: _NUM for f in MOTOR_FIELDS}},
        },
        "imu": {
            "title": "tracksense.ImuDecimated",
            "type": "object",
            "description": f"Mean over 1/{DECIMATED_HZ:g} s: m/s^2, rad/s (ENU)",
            "properties": {"timestamp": _TIME, **{f: _NUM for f in IMU_FIELDS}},
        },
        "imu_spectrum": {
            "title": "tracksense.ImuSpectrum",
            "type": "object",
            "description": "Welch PSD of the window's specific force [dB re 1 (m/s^2)^2/Hz]",
            "properties": {
                "timestamp": _TIME,
                "window_start": _NUM,
                "window_end": _NUM,
                "frequency_hz": {"type": "array", "items": {"type": "number"}},
                **axes,
            },
        },
    }


class _Decimator:
    """Samples -> means over fixed time bins (NaN left out), each published once a later
    bin starts; vectorised over a block (one message per bin is the cost that remains)."""

    def __init__(self, bin_ns: int, width: int) -> None:
        self.bin_ns = bin_ns
        self._bin: int | None = None  # the open bin and its running sums / counts
        self._sum = np.zeros(width)
        self._n = np.zeros(width)

    def add(self, t_ns: np.ndarray, data: np.ndarray) -> list[tuple[int, np.ndarray]]:
        if not len(t_ns):
            return []
        bins = np.asarray(t_ns) // self.bin_ns
        starts = np.flatnonzero(np.r_[True, bins[1:] != bins[:-1]])
        finite = np.isfinite(data)
        sums = np.add.reduceat(np.where(finite, data, 0.0), starts, axis=0)
        counts = np.add.reduceat(finite, starts, axis=0).astype(float)
        ids = bins[starts].tolist()
        out: list[tuple[int, np.ndarray]] = []
        if self._bin is not None:
            if ids[0] == self._bin:
                sums[0] += self._sum
                counts[0] += self._n
            else:
                out.append(self._mean(self._bin, self._sum, self._n))
        out += [self._mean(b, sums[i], counts[i]) for i, b in enumerate(ids[:-1])]
        self._bin, self._sum, self._n = ids[-1], sums[-1], counts[-1]
        return out

    def _mean(self, b: int, total: np.ndarray, n: np.ndarray) -> tuple[int, np.ndarray]:
        with np.errstate(invalid="ignore", divide="ignore"):
            return b * self.bin_ns, np.where(n > 0, total / n, np.nan)


class FoxgloveView:
    """Serve the live loop's output over foxglove-sdk's WebSocket server.

    Parameters
    ----------
    host, port : str, int
        Where the server listens (port 0: any free port, see :attr:`port`).
    classes : sequence of str
        The model's classes (the probability fields of the decision schema).
    feature_names : sequence of str
        The feature columns published per window.
    welch_segment_s : float
        Welch segment length of the spectrum [s] (the features' own).
    queue_size : int
        Items waiting for the publisher thread; beyond it the newest are dropped, counted.
    """

    def __init__(
        self,
        host: str,
        port: int,
        *,
        classes: Sequence[str],
        feature_names: Sequence[str],
        welch_segment_s: float,
        queue_size: int = QUEUE_SIZE,
        name: str = "tracksense",
    ) -> None:
        self.host, self.requested_port, self.name = host, port, name
        self.classes = [str(c) for c in classes]
        self.feature_names = [str(f) for f in feature_names]
        self.welch_segment_s = float(welch_segment_s)
        self.queue: queue.Queue[Any] = queue.Queue(queue_size)
        self.drops = 0
        self.published = dict.fromkeys(TOPICS, 0)
        self.errors: list[str] = []
        self._server: Any = None
        self._context: Any = None
        self._channels: dict[str, Any] = {}
        self._thread: threading.Thread | None = None
        bin_ns = round(1e9 / DECIMATED_HZ)
        self._decimate = {"imu": _Decimator(bin_ns, 6), "motors": _Decimator(bin_ns, 4)}
        self._imu: deque[tuple[np.ndarray, np.ndarray]] = deque()
        self._rows: dict[float, dict[str, Any]] = {}
        self.on_error: Callable[[str], None] | None = None

    # -- life cycle --------------------------------------------------------------------
    @property
    def thread(self) -> threading.Thread | None:
        """The publisher thread (while started)."""
        return self._thread

    @property
    def port(self) -> int:
        return int(self._server.port) if self._server is not None else self.requested_port

    def start(self) -> FoxgloveView:
        """Start the server (TracksenseError when the address cannot be bound) and the
        publisher thread."""
        try:
            import foxglove
            from foxglove.channels import LogChannel
        except ImportError as err:
            raise TracksenseError(
                "--foxglove needs foxglove-sdk: pip install 'tracksense[foxglove]'"
            ) from err

        # the channels live as long as their context: keep it
        self._context = context = foxglove.Context()
        try:
            self._server = foxglove.start_server(
                name=self.name,
                host=self.host,
                port=self.requested_port,
                context=context,
                capabilities=[foxglove.Capability.Time],
            )
        except Exception as err:  # the SDK raises its own error types
            raise TracksenseError(
                f"--foxglove {self.host}:{self.requested_port}: cannot serve: {err}"
            ) from err
        for key, schema in _schemas(self.classes, self.feature_names).items():
            self._channels[key] = foxglove.Channel(TOPICS[key], schema=schema, context=context)
        self._channels["log"] = LogChannel(TOPICS["log"], context=context)
        self._thread = threading.Thread(target=self._loop, name="live-foxglove", daemon=True)
        self._thread.start()
        return self

    def stop(self, linger_s: float = LINGER_S) -> dict[str, Any]:
        """Publish what is queued, give the clients ``linger_s`` to receive it, stop the
        server; counts of what went out and was dropped."""
        if self._thread is not None:
            while self._thread.is_alive():
                try:
                    self.queue.put(_END, timeout=0.1)
                    break
                except queue.Full:
                    continue
            self._thread.join()
            self._thread = None
        if self._server is not None:
            time.sleep(linger_s)
            self._server.stop()
            self._server = None
        return {"published": dict(self.published), "drops": self.drops, "errors": self.errors}

    def attach(self, classifier: Any) -> Callable[[Any], None]:
        """Take a LiveClassifier's blocks and rows; returns the decision sink to add."""
        classifier.row_sink, classifier.block_sink = self.on_row, self.on_block
        return self.on_decision

    # -- producer side (the classifier thread): references only, never blocks ------------
    def _put(self, item: tuple[Any, ...]) -> None:
        try:
            self.queue.put_nowait(item)
        except queue.Full:
            self.drops += 1

    def on_block(self, stream: str, t_ns: np.ndarray, data: np.ndarray) -> None:
        """A block of decoded samples (host ns, columns as LiveClassifier.push_block)."""
        self._put(("block", stream, t_ns, data))

    def on_row(self, row: dict[str, Any]) -> None:
        """A window's feature row (published with its decision, which carries the clock)."""
        self._put(("row", row))

    def on_decision(self, d: Any) -> None:
        """A :class:`~tracksense.pipeline.decision.Decision`."""
        self._put(("decision", d))

    # -- publisher thread --------------------------------------------------------------
    def _loop(self) -> None:
        while True:
            try:
                item = self.queue.get(timeout=GET_TIMEOUT_S)
            except queue.Empty:
                continue
            if item is _END:
                return
            try:
                kind = item[0]
                if kind == "block":
                    self._publish_block(item[1], item[2], item[3])
                elif kind == "row":
                    self._rows[float(item[1]["t_end"])] = item[1]
                else:
                    self._publish_decision(item[1])
            except Exception as err:  # the view must never stop the live loop
                if len(self.errors) < 10:
                    self.errors.append(f"{type(err).__name__}: {err}")

    def _log(self, key: str, msg: dict[str, Any], t_ns: int) -> None:
        self._channels[key].log(msg, log_time=int(t_ns))
        self.published[key] += 1

    def _publish_block(self, stream: str, t_ns: np.ndarray, data: np.ndarray) -> None:
        fields = IMU_FIELDS if stream == "imu" else MOTOR_FIELDS
        key = "imu" if stream == "imu" else "motors"
        for t_bin, mean in self._decimate[stream].add(t_ns, data):
            msg = {"timestamp": _stamp(t_bin), **dict(zip(fields, map(_number, mean), strict=True))}
            self._log(key, msg, t_bin)
        if stream == "imu":
            self._imu.append((t_ns, data))
            while self._imu and int(t_ns[-1] - self._imu[0][0][-1]) > SPECTRUM_HISTORY_S * 1e9:
                self._imu.popleft()
        if len(t_ns):  # the clients' clock follows the data (Time capability)
            self._server.broadcast_time(int(t_ns[-1]))

    def _publish_decision(self, d: Any) -> None:
        t_ns = int(d.t_ns)
        stamp = _stamp(t_ns)
        window = math.isfinite(d.t_end)
        msg = {
            "timestamp": stamp,
            "t": d.t,
            "label": d.label,
            "class_id": int(d.class_id),
            "valid": bool(d.valid),
            "reason": d.reason,
            "detail": d.detail,
            "confidence": _number(d.confidence),
            "probabilities": {k: _number(v) for k, v in d.probabilities.items()},
            "raw_label": d.raw_label,
            "raw_probabilities": {k: _number(v) for k, v in d.raw_probabilities.items()},
            "filtered": [{"label": k, "value": _number(v)} for k, v in d.probabilities.items()],
            "raw": [{"label": k, "value": _number(v)} for k, v in d.raw_probabilities.items()],
            "window_start": _number(d.t_start),
            "window_end": _number(d.t_end),
        }
        self._log("decision", msg, t_ns)
        state = {k: msg[k] for k in ("label", "class_id", "valid", "reason")}
        self._log("terrain", {"timestamp": stamp, **state}, t_ns)
        if d.reason != "ok":
            self._publish_report(d, t_ns)
        row = self._rows.pop(float(d.t_end), None) if window else None
        if row is not None:
            # rows of windows whose decision was dropped would pile up: keep the recent
            self._rows = {k: v for k, v in self._rows.items() if k > d.t_end}
            self._publish_features(row, d, t_ns)

    def _publish_report(self, d: Any, t_ns: int) -> None:
        from foxglove.messages import Log, LogLevel, Timestamp

        what = f"{d.reason}: terrain {d.label}" + (f" ({d.detail})" if d.detail else "")
        if math.isfinite(d.t_end):
            what += f", window {d.t_start:.3f}-{d.t_end:.3f} s"
        log = Log(
            timestamp=Timestamp(t_ns // 1_000_000_000, t_ns % 1_000_000_000),
            level=LogLevel.Warning,
            message=what,
            name="tracksense.live",
        )
        self._channels["log"].log(log, log_time=t_ns)
        self.published["log"] += 1

    def _publish_features(self, row: dict[str, Any], d: Any, t_ns: int) -> None:
        stamp = _stamp(t_ns)
        values = {n: _number(row.get(n)) for n in self.feature_names}
        msg = {
            "timestamp": stamp,
            "window_start": _number(d.t_start),
            "window_end": _number(d.t_end),
            "valid": bool(row.get("valid", False)),
            "invalid_reason": str(row.get("invalid_reason") or ""),
            **values,
        }
        if d.estimates:
            msg["estimates"] = dict(d.estimates)
        self._log("features", msg, t_ns)
        spectrum = self._spectrum(t_ns - round((d.t_end - d.t_start) * 1e9), t_ns)
        if spectrum is not None:
            f, db = spectrum
            msg = {
                "timestamp": stamp,
                "window_start": _number(d.t_start),
                "window_end": _number(d.t_end),
                "frequency_hz": [round(float(x), 4) for x in f],
                **{
                    axis: [_number(round(float(v), 3)) for v in db[k]]
                    for k, axis in enumerate(("acc_x_db", "acc_y_db", "acc_z_db"))
                },
            }
            self._log("imu_spectrum", msg, t_ns)

    def _spectrum(self, start_ns: int, end_ns: int) -> tuple[np.ndarray, np.ndarray] | None:
        """Welch PSD [dB] of the specific force samples in [start, end), per axis."""
        from tracksense.features.spectra import welch_psd

        if not self._imu:
            return None
        t = np.concatenate([b[0] for b in self._imu])
        a = np.concatenate([b[1][:, :3] for b in self._imu])
        keep = (t >= start_ns) & (t < end_ns)
        if keep.sum() < 3:
            return None
        fs = 1e9 / float(np.median(np.diff(t[keep])))  # the stream's own rate
        nperseg = round(self.welch_segment_s * fs)
        if keep.sum() < nperseg:
            return None
        x = a[keep].T
        x = np.where(np.isfinite(x), x, np.nanmean(x, axis=1, keepdims=True))
        f, P = welch_psd(x, fs=fs, nperseg=nperseg, axis=-1)
        with np.errstate(divide="ignore"):
            db = 10 * np.log10(P)
        return f, np.where(np.isfinite(db), db, np.nan)


def serve_line(view: FoxgloveView) -> str:
    """The line a command prints when it starts serving."""
    host = f"[{view.host}]" if ":" in view.host else view.host  # an IPv6 literal (RFC 3986)
    where = f"ws://{host}:{view.port}"
    line = f"foxglove: serving on {where} (open it in Foxglove: Open connection)"
    if view.host not in ("127.0.0.1", "localhost", "::1"):
        line += f"; listening on {view.host}, not only this computer"
    return line
