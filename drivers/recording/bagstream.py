"""A bag read in time-ordered rounds, so an import holds a few batches, not the whole bag.

rosbags yields a bag's messages in log-time order. Every ``BATCH`` messages, the pending
messages of each topic are decoded column-wise (:mod:`.rosmsg`) into that topic's buffer,
and everything older than the **horizon** is handed on as one round: the horizon is the
latest time every IMU/motor topic has reached, rounded down to the 0.5 s block grid of
each stream, so the blocks a writer cuts from the rounds are the blocks it would cut from
the whole streams. A motor role from another topic is interpolated from that topic's
buffer, which keeps its last sample before the horizon for the next round.

A sample whose time lies before what its topic already handed on (a header stamp that
lags its log time by more than the other topics' lead) is dropped and counted in
:attr:`BagStream.late`; rounds never go back in time.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from types import TracebackType
from typing import Any, Self

import numpy as np

from tracksense.config import FeaturesConfig, VehicleConfig
from tracksense.drivers.recording.bagclock import TopicClock, check_clocks
from tracksense.drivers.recording.bags import (
    SIDES,
    TopicMap,
    check_sequential_bags,
    imu_block,
    motor_block,
    open_bag,
)
from tracksense.drivers.recording.blocks import BLOCK_S, ImportedRun, grid_cut
from tracksense.drivers.recording.rosmsg import ColumnDecoder
from tracksense.errors import RecordingError

__all__ = ["BATCH", "BagStream"]

BATCH = 1 << 16  # messages read between two rounds
_Buffer = tuple[np.ndarray, dict[str, np.ndarray]]


def _take(buf: _Buffer, a: int, b: int | None = None) -> _Buffer:
    t, cols = buf
    return t[a:b], {k: v[a:b] for k, v in cols.items()}


def _join(old: _Buffer | None, new: _Buffer) -> _Buffer:
    if old is None or len(old[0]) == 0:
        return new
    t = np.concatenate([old[0], new[0]])
    cols = {k: np.concatenate([old[1][k], new[1][k]]) for k in new[1]}
    if old[0][-1] > new[0][0]:  # the new batch reaches back into the buffer
        order = np.argsort(t, kind="stable")
        t, cols = t[order], {k: v[order] for k, v in cols.items()}
    return t, cols


class BagStream:
    """The IMU, motor and label topics of a bag, as rounds of :class:`ImportedRun`.

    Use as a context manager; :meth:`rounds` reads the bag once. ``metadata``, ``roles``,
    ``counts`` and ``missing`` are known on opening, ``fast``/``slow``/``late`` after.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        config: VehicleConfig | None = None,
        imu_only: bool = False,
        block_s: float = BLOCK_S,
    ) -> None:
        self.path = str(path)
        self.reader, self.kind = open_bag(path)
        try:
            info = self.reader.topics
            types = {t: i.msgtype or "" for t, i in info.items()}
            self.counts = {t: int(i.msgcount) for t, i in info.items()}
            fielddefs = self.reader.typestore.fielddefs
            self.map = TopicMap(types, fielddefs, config, self.path, imu_only=imu_only)
            sprocket = not imu_only and any(
                self.map.roles[f"speed_{s}"].kind == "sprocket" for s in SIDES
            )
            if sprocket and config is None:
                raise RecordingError(f"{path}: sprocket speeds (rad/s) need a vehicle config")
            if self.kind == "ROS 1 bag folder":  # split in time: the mapped topics' spans
                mapped = {self.map.imu, *(r.topic for r in self.map.roles.values())}
                check_sequential_bags(Path(path), self.reader.readers, mapped)
        except BaseException:
            self.reader.close()
            raise
        self.imu_only = imu_only
        self.radius = config.drivetrain.sprocket_radius_m if config is not None else None
        self.block_ns = round(block_s * 1e9)
        m = self.map
        self.roles = {"imu": m.imu, **{r: role.topic for r, role in m.roles.items()}}
        if m.label:
            self.roles["label"] = m.label
        self.missing = list(m.missing)
        self.metadata = {
            "source": "ros1_bag" if self.kind.startswith("ROS 1") else "ros2_bag",
            "source_kind": self.kind,
            "source_files": str(Path(path).resolve()),
            "ros_topic_imu": m.imu,
            **{f"ros_source_{r}": role.what for r, role in m.roles.items()},
            **({"ros_topic_label": m.label} if m.label else {}),
        }
        self.fast = self.slow = self.late = 0
        header = m.ros.time_source == "header"
        features = config.features if config is not None else FeaturesConfig()
        self.tol_ns = round(features.max_gap_s * 1e9)
        self.window_ns = round(features.window_s * 1e9)
        span = int(self.reader.duration) + self.tol_ns
        self.clocks = {
            name: TopicClock(name, header=header and t.stamped, span_ns=span)
            for name, t in m.topics.items()
        }
        self.skipped = 0  # JointState messages of other joints (another publisher)
        self._buf: dict[str, _Buffer] = {}
        self._handed: dict[str, int] = {}  # topic -> times before this are handed on
        self._t0: dict[str, int] = {}  # stream -> its first sample (the block grid)

    # -- life cycle --------------------------------------------------------------------
    def close(self) -> None:
        if self.reader is not None:
            self.reader.close()
            self.reader = None

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    # -- reading -----------------------------------------------------------------------
    def rounds(self) -> Iterator[ImportedRun]:
        """Rounds in time order: imu, motors (None with ``imu_only``) and labels of each."""
        try:
            yield from self._rounds()
        except RecordingError as err:
            text = str(err)
            where = text if text.startswith(self.path) else f"{self.path}: {text}"
            raise RecordingError(where) from err
        except Exception as err:  # rosbags: a damaged chunk, bad CDR, a truncated file
            text = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
            raise RecordingError(f"{self.path}: cannot read the {self.kind}: {text}") from err

    def _rounds(self) -> Iterator[ImportedRun]:
        reader, m = self.reader, self.map
        topics = m.topics
        ros1 = not reader.is2
        decoders = {
            name: ColumnDecoder(reader.typestore, t.msgtype, ros1=ros1, resolve=t.resolve)
            for name, t in topics.items()
        }
        pending: dict[str, tuple[list[Any], list[int]]] = {name: ([], []) for name in topics}
        labels: list[tuple[int, str, str]] = []
        conns = [c for c in reader.connections if c.topic in topics or c.topic == m.label]
        n = 0
        for conn, log_t, raw in reader.messages(connections=conns):
            topic = conn.topic
            if topic == m.label:
                msg = reader.deserialize(raw, conn.msgtype)
                labels.append((int(log_t), str(msg.data), "bag"))
                if topic not in topics:
                    continue
            raws, times = pending[topic]
            raws.append(raw)
            times.append(log_t)
            n += 1
            if n >= BATCH:
                self._decode(pending, decoders)
                n = 0
                piece = self._emit(final=False)
                if piece is not None:
                    piece.labels, labels = labels, []
                    yield piece
        self._decode(pending, decoders)
        m.check_joints(self.skipped)
        order = [m.imu, *sorted(set(self.clocks) - {m.imu})]
        check_clocks([self.clocks[name] for name in order], self.tol_ns, self.window_ns)
        piece = self._emit(final=True)
        assert piece is not None
        piece.labels = labels
        self.fast = sum(d.fast for d in decoders.values())
        self.slow = sum(d.slow for d in decoders.values())
        yield piece

    def _decode(self, pending: dict, decoders: dict[str, ColumnDecoder]) -> None:
        for name, (raws, times) in pending.items():
            if not raws:
                continue
            cols = decoders[name].decode(raws)
            log_t = np.array(times, np.int64)
            pending[name] = ([], [])
            keep = self.map.kept_rows(name, cols, len(log_t))
            if keep is not None:  # messages of another publisher on the topic: left out
                self.skipped += len(log_t) - int(keep.sum())
                if not keep.any():
                    continue
                log_t, cols = log_t[keep], {k: v[keep] for k, v in cols.items()}
            t = self.clocks[name].times(cols, log_t)
            cols.pop("_sec", None), cols.pop("_nsec", None)
            if (np.diff(t) < 0).any():
                order = np.argsort(t, kind="stable")
                t, cols = t[order], {k: v[order] for k, v in cols.items()}
            start = int(np.searchsorted(t, self._handed.get(name, -(2**63)), side="left"))
            self.late += start  # before what this topic already handed on
            self._buf[name] = _join(self._buf.get(name), _take((t, cols), start))

    def _horizon(self, final: bool) -> int | None:
        if final:
            return None
        lasts = []
        for topic in {self.map.imu, *(r.topic for r in self.map.roles.values())}:
            buf = self._buf.get(topic)
            if buf is None or len(buf[0]) == 0:
                return -1  # a topic without data yet: wait for it
            lasts.append(int(buf[0][-1]))
        return min(lasts)

    def _emit(self, *, final: bool) -> ImportedRun | None:
        horizon = self._horizon(final)
        if horizon == -1:
            return None
        m = self.map
        out = ImportedRun()
        imu_buf = self._buf.get(m.imu, (np.zeros(0, np.int64), {}))
        k, cut = self._cut("imu", m.imu, imu_buf[0], horizon)
        out.imu = imu_block(*_take(imu_buf, 0, k)) if k else None
        self._buf[m.imu] = _take(imu_buf, k)
        self._handed[m.imu] = cut
        if self.imu_only:
            return out
        base = m.roles["current_left"].topic
        base_buf = self._buf.get(base, (np.zeros(0, np.int64), {}))
        k, cut = self._cut("motors", base, base_buf[0], horizon)
        if k:
            data = {topic: self._buf[topic] for topic in {r.topic for r in m.roles.values()}}
            data[base] = _take(base_buf, 0, k)
            out.motors = motor_block(m, data, self.radius)
        self._buf[base] = _take(base_buf, k)
        self._handed[base] = cut
        for topic in {r.topic for r in m.roles.values()} - {base}:
            t, _ = buf = self._buf[topic]
            keep = max(0, int(np.searchsorted(t, cut, side="left")) - 1)  # a left neighbour
            self._buf[topic] = _take(buf, keep)
            if len(t):
                self._handed[topic] = int(t[keep]) if keep < len(t) else cut
        return out

    def _cut(self, stream: str, topic: str, t: np.ndarray, horizon: int | None) -> tuple[int, int]:
        """(samples of ``t`` to hand on, the time they end at) under ``horizon``."""
        if len(t) == 0:
            return 0, self._handed.get(topic, -(2**63))
        t0 = self._t0.setdefault(stream, int(t[0]))
        cut = grid_cut(t0, horizon, self.block_ns)
        return int(np.searchsorted(t, cut, side="left")), cut
