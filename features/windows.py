"""Windowed feature extraction: one implementation for batch and streaming.

Windows of ``window_s`` seconds start every ``hop_s`` seconds from the first sample of the
recording; a window holds the samples with ``t_start <= t < t_start + window_s``. Every
feature of a window is computed from the samples inside it only (the yaw rate is resampled
onto motor time from the window's own IMU samples), so a window's row does not depend on how
the data arrived. :class:`StreamingExtractor` buffers blocks and computes a window as soon as
both streams have passed its end; :func:`extract_windows` is the same extractor fed with the
whole recording at once, so batch and streaming are one code path.

Validity: each stream of a window needs ``rate * window_s * min_valid_fraction`` samples,
``rate`` the stream's rate measured from its timestamps (:mod:`.rates`; the vehicle file's
``sensors`` rates are nominal, a stream more than 10 % off them gets one warning line and is
processed at its own rate), no gap above ``max(config.features.max_gap_s,
gap_periods * median sample period)`` (the window edges count) and no NaN. Each feature
family has its own condition on the manoeuvre: current statistics need the vehicle to move,
the equivalent track enough turning, mu_R enough straight motion. An unusable feature is NaN,
with the reason in ``invalid_reason`` (the window) or ``nan_reasons`` (a feature); nothing is
filled in and no input raises an exception besides a malformed table (missing columns).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Iterable, Mapping
from typing import Any

import numpy as np

from tracksense.config import VehicleConfig
from tracksense.errors import FeatureError
from tracksense.features.context import CausalContext
from tracksense.features.early_close import SpacingBound
from tracksense.features.held_blocks import HeldBlocks
from tracksense.features.motor_window import TrackAhead
from tracksense.features.rates import StreamRate, check_band_below_nyquist, device_clock_s
from tracksense.features.table import (
    CONTRACT_COLUMNS,
    FEATURE_COLUMNS,
    rows_to_frame,
)
from tracksense.features.welch import SegmentSpectra
from tracksense.features.welch_ahead import WelchAhead
from tracksense.features.window_features import (
    IMU_COLUMNS,
    MOTOR_COLUMNS,
    compute_windows,
    statistics_band_warning,
)
from tracksense.features.window_grid import windows_with_samples
from tracksense.features.window_settings import WindowSettings

_STREAMS = {"imu": IMU_COLUMNS, "motors": MOTOR_COLUMNS}
_RATE_KEYS = {"imu": "imu_rate_hz", "motors": "motor_rate_hz"}
# The rows of each stream's blocks that get Welch spectra (the IMU axes, the motor currents)
_WELCH_ROWS = {"imu": slice(1, len(IMU_COLUMNS)), "motors": slice(1, 3)}
# Up to this many windows to close, each is tested for samples directly (no search for runs)
_FEW_WINDOWS = 4
# Columns kept free after each stream's held samples between pushes (a closing push's own
# samples fit: up to ~2.5 s of a 400 Hz IMU)
_ROOM_SAMPLES = 1024
log = logging.getLogger(__name__)

__all__ = [
    "IMU_COLUMNS",
    "MOTOR_COLUMNS",
    "StreamingExtractor",
    "WindowSettings",
    "extract_windows",
    "windows_with_samples",
]


class StreamingExtractor:
    """Window features from IMU and motor blocks pushed as they arrive.

    Parameters
    ----------
    config : VehicleConfig
        Vehicle constants, nominal sample rates, segmentation and feature settings.
    window_s, hop_s : float, optional
        Window length and hop [s]; default ``config.features.window_s`` / ``hop_s``.
    recording, label : str
        Copied into every row.
    settings : WindowSettings, optional
        Algorithm settings.
    source : str, optional
        The file the data comes from, named in warnings and errors (default ``recording``).
    on_warning : callable, optional
        Called with each warning line (a stream's measured rate off its nominal rate);
        default: a ``logging`` warning. The lines are also kept in :attr:`warnings`.
    close_early : iterable of str
        Streams (``"imu"``, ``"motors"``) whose windows may close on the last sample before
        their end (see Notes); settable as :attr:`close_early` before data comes.
    clock_slew : mapping of str to float
        Per stream, the largest share of an interval of its own clock by which its host
        times may shorten it (the IMU's alignment, :mod:`.early_close`); default none.
    look_ahead : bool
        Run the next window's equivalent-track filter and Welch segments once its samples
        are in, after a push that closes nothing (default): what makes a live loop's closing
        push cheap. Off for pushes of many windows each (``extract``), where that work is
        never used; the rows are the same.

    Notes
    -----
    Blocks of each stream must come in time order; a sample whose ``t`` is NaN or not
    later than every earlier sample of its stream is dropped (the batch path applies the same
    rule). A window is computed once both streams have a sample at or after its end, or, for a
    stream in ``close_early`` whose rate is measured, a sample whose next one cannot come
    before the end (:meth:`lead_s`, :mod:`.early_close`: within the smallest interval the
    stream has shown, or that its clock less its slew allows); a sample that still comes
    stamped before the end of a window already computed is used by the later windows and
    counted in :attr:`late`. At :meth:`flush` the remaining windows ending at most
    ``config.features.max_gap_s`` after the last sample are computed. Windows with no sample
    of either stream are skipped. Buffers keep only the samples of windows not yet computed.

    Each stream is judged at its measured rate (:class:`~tracksense.features.rates.StreamRate`:
    the median interval of its first samples; fixed after them, so the hot path does not
    recompute it). A ``features.fundamental_band_hz`` wholly above the measured IMU Nyquist
    frequency raises :class:`~tracksense.errors.FeatureError` at the first window.
    """

    def __init__(
        self,
        config: VehicleConfig,
        window_s: float | None = None,
        hop_s: float | None = None,
        *,
        recording: str = "",
        label: str = "",
        settings: WindowSettings | None = None,
        source: str = "",
        on_warning: Callable[[str], None] | None = None,
        close_early: Iterable[str] = (),
        clock_slew: Mapping[str, float] | None = None,
        look_ahead: bool = True,
    ) -> None:
        self.config = config
        self.window_s = float(window_s if window_s is not None else config.features.window_s)
        self.hop_s = float(hop_s if hop_s is not None else config.features.hop_s)
        if not (self.window_s > 0 and self.hop_s > 0):
            raise FeatureError(f"window_s and hop_s must be > 0, got {self.window_s}, {self.hop_s}")
        self.recording = recording
        self.label = label
        self.settings = settings or WindowSettings()
        self.source = source or recording
        self.warnings: list[str] = []
        self._on_warning = on_warning or log.warning
        self.rates = {
            s: StreamRate(s, getattr(config.sensors, key), f"sensors.{key}")
            for s, key in _RATE_KEYS.items()
        }
        self._band_checked = False
        self._held = {k: HeldBlocks(len(c)) for k, c in _STREAMS.items()}
        self._first = {k: math.nan for k in _STREAMS}
        self._last = {k: -math.inf for k in _STREAMS}
        # _last is a watermark (advance), not a sample: it earns no early-close lead
        self._watermarked = {k: False for k in _STREAMS}
        # samples left out: not later than the stream's last one, or than its watermark
        # (or, with close_early, of a window already computed)
        self.late = {k: 0 for k in _STREAMS}
        self.close_early = frozenset(close_early)
        unknown = sorted(self.close_early - set(_STREAMS))
        if unknown:
            raise FeatureError(f"unknown stream {unknown[0]!r} (known: {', '.join(_STREAMS)})")
        slew = dict(clock_slew or {})
        self._spacing = {k: SpacingBound(slew.get(k, 0.0)) for k in _STREAMS}
        self._closed_end = -math.inf  # end of the last window computed
        self._forget_at = math.nan  # Welch segments before this time [s] are to be dropped
        # Welch segment spectra kept between windows (shared, or computed ahead)
        self._spectra = {k: SegmentSpectra() for k in _WELCH_ROWS}
        self._welch_ahead = {k: WelchAhead(r, self._spectra[k]) for k, r in _WELCH_ROWS.items()}
        self._track = TrackAhead()  # the equivalent-track filter run ahead
        self.look_ahead = look_ahead
        self._origin = math.nan
        self._k = 0
        k_ctx = config.features.context_windows
        self._context = CausalContext(FEATURE_COLUMNS, k_ctx) if k_ctx > 0 else None

    @property
    def context_names(self) -> tuple[str, ...]:
        """The causal-context columns the rows carry after the contract columns (none when
        ``config.features.context_windows`` is 0)."""
        return tuple(self._context.names) if self._context is not None else ()

    def _finish(self, rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
        """Add the causal-context columns (``config.features.context_windows``) to new rows."""
        if self._context is not None:
            for row in rows:
                row.update(self._context.update(row))
        return rows

    def push_imu(
        self,
        t: np.ndarray,
        ax: np.ndarray,
        ay: np.ndarray,
        az: np.ndarray,
        gx: np.ndarray,
        gy: np.ndarray,
        gz: np.ndarray,
        *,
        clock: np.ndarray | None = None,
    ) -> list[dict[str, Any]]:
        """Add an IMU block (t [s], specific force [m/s^2], z up, rates [rad/s]; ``clock``
        the device times [s] of the same samples, NaN where none: the rate is measured on
        them); the rows of the windows it completed."""
        self._append("imu", (t, ax, ay, az, gx, gy, gz), clock)
        return self._finish(_rows(self._drain(final=False)))

    def push_motors(
        self,
        t: np.ndarray,
        current_left: np.ndarray,
        current_right: np.ndarray,
        speed_left: np.ndarray,
        speed_right: np.ndarray,
    ) -> list[dict[str, Any]]:
        """Add a motor block (t [s], currents [A], track speeds [m/s], forward positive); the
        rows of the windows it completed."""
        self._append("motors", (t, current_left, current_right, speed_left, speed_right))
        return self._finish(_rows(self._drain(final=False)))

    def lead_s(self, stream: str) -> float:
        """How far before a window end [s] a sample of ``stream`` completes it: the
        smallest interval its next sample can come at (:class:`~.early_close.SpacingBound`)
        once its rate is measured, for a stream in :attr:`close_early`; else 0 (a sample at
        or after the end)."""
        if stream not in self.close_early or not self.rates[stream].frozen:
            return 0.0
        return self._spacing[stream].lead_s()

    def reach_s(self, stream: str, last: float | None = None) -> float:
        """Windows ending by this time [s] are complete for ``stream`` once its last sample
        (``last``, default the one in) is in: the earliest time its next sample can carry
        (:meth:`~.early_close.SpacingBound.reach_s`), for a stream that may close early;
        else the last sample's own time (a watermark's, with no lead)."""
        if last is None:
            last = self._last[stream]
            if self._watermarked[stream]:
                return last
        if self.lead_s(stream) == 0.0:
            return last
        return self._spacing[stream].reach_s(last)

    def measuring(self, stream: str) -> bool:
        """True while ``stream`` may close early but its rate (so its lead) is not measured:
        a caller holding samples back until a window end should hand them over now."""
        return stream in self.close_early and not self.rates[stream].frozen

    @property
    def next_window_end(self) -> float:
        """End [s] of the next window still to close (NaN before the origin is known)."""
        return self._origin + self._k * self.hop_s + self.window_s

    def advance(self, stream: str, t: float) -> list[dict[str, Any]]:
        """A watermark: no sample of ``stream`` stamped before ``t`` [s] is still to come
        (the live loop found it silent). The windows ending by then close with what arrived
        (a window missing that stream's samples is flagged invalid by its checks); a sample
        stamped before ``t`` that still comes is left out and counted in :attr:`late`.

        Returns the rows of the windows it completed.
        """
        _columns_of(stream)
        if math.isnan(self._first[stream]) or not t > self._last[stream]:
            return []
        self._last[stream] = float(t)
        self._watermarked[stream] = True
        return self._finish(_rows(self._drain(final=False)))

    def flush(self) -> list[dict[str, Any]]:
        """End of the recording: rows of the remaining complete windows."""
        return self._finish(_rows(self._drain(final=True)))

    def table(self, rows: list[dict[str, Any]]) -> Any:
        """The feature table (``pandas.DataFrame``) of rows this extractor returned, with
        the causal-context columns when the config asks for them (as :func:`extract_windows`)."""
        if self._context is None:
            return rows_to_frame(rows)
        import pandas as pd

        names = self._context.names
        ctx = pd.DataFrame({n: np.array([r[n] for r in rows], dtype=float) for n in names})
        return pd.concat([rows_to_frame(rows), ctx], axis=1)

    def column_block(self, stream: str, n: int) -> np.ndarray:
        """An empty (columns, ``n``) block to fill and hand to :meth:`push_columns`, placed
        after the samples held of ``stream``: pushed next and in time order, it joins them
        without the copy a window across the two would need."""
        _columns_of(stream)
        return self._held[stream].reserve(n)

    def push_columns(
        self, stream: str, block: np.ndarray, clock: np.ndarray | None = None
    ) -> list[dict[str, Any]]:
        """:meth:`push_imu` / :meth:`push_motors` with the block as one float array of
        (columns in their argument order, samples), kept without a copy (the caller must not
        write to it afterwards); ``clock`` as in :meth:`push_imu`. The rows of the windows it
        completed."""
        names = _columns_of(stream)
        whole = self._held[stream].claim(block)
        if whole is None:
            whole = None  # not the block reserved, or the samples held have changed
            block = np.ascontiguousarray(block, dtype=float)
        clock = None if clock is None else np.asarray(clock, dtype=float).ravel()
        ok = block.ndim == 2 and block.shape[0] == len(names)
        if not ok or (clock is not None and clock.shape != block.shape[1:]):
            got = f"{block.shape}" + ("" if clock is None else f" with {clock.size} clock times")
            raise FeatureError(f"{stream} block must be ({', '.join(names)}) x samples, got {got}")
        self._add_block(stream, block, clock, whole)
        return self._finish(_rows(self._drain(final=False)))

    def _append(self, stream: str, arrays: tuple[Any, ...], clock: Any = None) -> None:
        names = (*_STREAMS[stream], *(() if clock is None else ("clock",)))
        cols = [np.asarray(a, dtype=float) for a in (*arrays, clock) if a is not None]
        # 1-D columns as they are (a column of a row-major block is a strided view: its
        # ravel would copy it before the stack copies it again)
        cols = [c if c.ndim == 1 else c.ravel() for c in cols]
        if len({c.size for c in cols}) != 1:
            sizes = ", ".join(f"{n}={c.size}" for n, c in zip(names, cols, strict=True))
            raise FeatureError(f"{stream} block has columns of different lengths: {sizes}")
        n = len(_STREAMS[stream])
        self._add_block(stream, np.stack(cols[:n]), None if clock is None else cols[n])

    def _add_block(
        self, stream: str, block: np.ndarray, ck: np.ndarray | None, whole: Any = None
    ) -> None:
        """Add a block; ``whole``: the held samples followed by it (:meth:`column_block`)."""
        t = block[0]
        if t.size == 0:
            return
        dt = np.diff(t)
        # in order (the live loop's blocks): increasing after the last sample and finite at
        # both ends, so finite throughout, every sample kept; else the rule below
        if not (t[0] > self._last[stream] and math.isfinite(t[-1]) and (dt > 0).all()):
            finite = np.isfinite(t)
            # A sample must be later than every earlier one (of this block and the ones
            # before).
            tf = np.where(finite, t, -np.inf)
            prev = np.maximum.accumulate(np.concatenate(([self._last[stream]], tf[:-1])))
            keep = finite & (t > prev)
            self.late[stream] += int((finite & ~keep).sum())
            if not keep.any():
                return
            block, whole = block[:, keep], None
            ck = None if ck is None else ck[keep]
            dt = np.diff(block[0])
        tk = block[0]
        # later than the stream's last sample, but inside a window an early close computed
        if tk[0] < self._closed_end:
            self.late[stream] += int(np.count_nonzero(tk < self._closed_end))
        self._spacing[stream].add(tk, dt, ck)
        if math.isnan(self._first[stream]):
            self._first[stream] = float(tk[0])
        self._last[stream] = float(tk[-1])
        self._watermarked[stream] = False
        self._held[stream].add(block, whole)
        if self.rates[stream].add(tk, ck):
            self._warn(stream)

    def _warn(self, stream: str) -> None:
        """The stream's one warning line: its measured rate off the nominal, or its
        statistics band at or above its measured Nyquist frequency (those columns NaN)."""
        rate = self.rates[stream]
        if rate.warned:
            return
        rate.warned = True
        band = self.config.features.fundamental_band_hz if stream == "imu" else None
        line = rate.warning(self.source, band)
        clause = statistics_band_warning(self.config, stream, rate.hz)
        if clause is not None:
            line = (
                f"{line}; {clause}"
                if line is not None
                else f"{self.source or '<stream>'}: {stream} stream measured at "
                f"{rate.hz:.2f} Hz: {clause}"
            )
        if line is not None:
            self.warnings.append(line)
            self._on_warning(line)

    def _window_rates(self, ends: np.ndarray) -> dict[str, np.ndarray]:
        """Measured rate of each stream for windows ending at ``ends`` [Hz]."""
        rates = {s: r.at(ends) for s, r in self.rates.items()}
        if not self._band_checked:
            imu = rates["imu"][np.isfinite(rates["imu"])]
            if imu.size:
                check_band_below_nyquist(self.config, float(imu.min()), self.source)
                self._band_checked = self.rates["imu"].frozen
        return rates

    def _drain(self, *, final: bool) -> dict[str, Any] | None:
        firsts = [v for v in self._first.values() if not math.isnan(v)]
        if not firsts:
            return None
        if final:
            for s in _STREAMS:  # streams too short to finish measuring their rate
                self._warn(s)
            bound = max(self._last.values()) + self.config.features.max_gap_s
        else:
            if any(math.isnan(v) for v in self._first.values()):
                return None
            # a watermark promises nothing after itself: a window ending past it waits
            bound = min(self.reach_s(s) for s in _STREAMS)
        if math.isnan(self._origin):
            self._origin = min(firsts)
        k_hi = math.floor((bound - self._origin - self.window_s) / self.hop_s) + 2
        # the last window ending by the bound, without an array over the time span
        while k_hi >= self._k and self._origin + k_hi * self.hop_s + self.window_s > bound:
            k_hi -= 1
        if k_hi < self._k:
            if not final and self.look_ahead:
                self._ahead()
            return None
        stacked = {s: self._held[s].merged() for s in _STREAMS}
        data = {s: dict(zip(_STREAMS[s], stacked[s], strict=True)) for s in _STREAMS}
        if k_hi - self._k < _FEW_WINDOWS:  # the live loop: the exact test below decides
            k = np.arange(self._k, k_hi + 1)
        else:
            k = windows_with_samples(
                [data[s]["t"] for s in _STREAMS],
                self._origin, self._k, k_hi, self.window_s, self.hop_s,
            )  # fmt: skip
        starts = self._origin + k * self.hop_s
        # Skip windows that hold no sample of either stream (long silences).
        ends = starts + self.window_s
        if starts.size == 1:  # one window (the live loop): scalar searches
            a, b = float(starts[0]), float(ends[0])
            one = any(data[s]["t"].searchsorted(b) > data[s]["t"].searchsorted(a) for s in _STREAMS)
            has = np.array([one])
        else:
            has = np.zeros(starts.size, dtype=bool)
            for s in _STREAMS:
                t = data[s]["t"]
                has |= np.searchsorted(t, ends) > np.searchsorted(t, starts)
        self._k = k_hi + 1
        self._closed_end = max(self._closed_end, self._origin + k_hi * self.hop_s + self.window_s)
        next_start = self._origin + self._k * self.hop_s
        for s in _STREAMS:  # the samples from the next window on (t increases): views
            i = int(np.searchsorted(data[s]["t"], next_start, side="left"))
            self._held[s].keep_from(i)
        if not has.any():
            self._forget(next_start)
            return None
        starts = starts[has]
        self._forget(self._forget_at)  # what the last close left (unless a look-ahead ran)
        cols = compute_windows(
            data["imu"],
            data["motors"],
            starts,
            streams=stacked,
            config=self.config,
            window_s=self.window_s,
            settings=self.settings,
            recording=self.recording,
            label=self.label,
            rates_hz=self._window_rates(starts + self.window_s),
            spectra=self._spectra,
            track_memo=self._track.memo,
        )
        # the segments before the next window are dropped off the close: at the next
        # look-ahead, or before the next window computed
        self._forget_at = next_start
        return cols

    def _forget(self, start: float) -> None:
        if math.isnan(start):
            return
        for spectra in self._spectra.values():
            spectra.forget_before(start)
        self._forget_at = math.nan

    def _ahead(self) -> None:
        """Off the next window's close (the live loop): its equivalent-track filter
        (:class:`~.motor_window.TrackAhead`), and in one call its Welch segments but the last
        once the samples complete them (:class:`~.welch_ahead.WelchAhead`): the window reads
        the values it would compute."""
        self._forget(self._forget_at)
        for held in self._held.values():  # the next close copies only its own samples
            held.make_room(_ROOM_SAMPLES)
        start = self._origin + self._k * self.hop_s
        if self._track.due(start, min(self._last.values()), self.window_s):
            for held in self._held.values():
                held.merged()
            rates = [float(r.at(np.array([start + self.window_s]))[0]) for r in self.rates.values()]
            imu, mot = (self._held[s].blocks[0] for s in _STREAMS)
            self._track.run(imu, mot, start, self.window_s, rates, self.config, self.settings)
        segment_s = self.config.features.welch_segment_s
        for s, ahead in self._welch_ahead.items():
            ahead.run(start, self._last[s], self.rates[s], self._held[s], segment_s, self.window_s)


def _columns_of(stream: str) -> tuple[str, ...]:
    if stream not in _STREAMS:
        raise FeatureError(f"unknown stream {stream!r} (known: {', '.join(_STREAMS)})")
    return _STREAMS[stream]


def _rows(cols: dict[str, Any] | None) -> list[dict[str, Any]]:
    if cols is None:
        return []
    n = len(cols["t_start"])
    return [{c: cols[c][i] for c in CONTRACT_COLUMNS} for i in range(n)]


def _frame_arrays(df: Any, columns: tuple[str, ...], what: str) -> list[np.ndarray]:
    present = set(getattr(df, "columns", ()))
    missing = [c for c in columns if c not in present]
    if missing:
        raise FeatureError(f"{what} table is missing columns: {', '.join(missing)}")
    return [df[c].to_numpy(dtype=float) for c in columns]


def extract_windows(
    imu_df: Any,
    motors_df: Any,
    config: VehicleConfig,
    *,
    window_s: float | None = None,
    hop_s: float | None = None,
    recording: str = "",
    label: str = "",
    settings: WindowSettings | None = None,
    source: str = "",
    on_warning: Callable[[str], None] | None = None,
) -> Any:
    """Feature table of a whole recording (the batch run of :class:`StreamingExtractor`).

    Parameters
    ----------
    imu_df : pandas.DataFrame
        Columns t [s], ax, ay, az [m/s^2, z up, gravity included], gx, gy, gz [rad/s].
    motors_df : pandas.DataFrame
        Columns t [s], current_left, current_right [A], speed_left, speed_right [m/s].
    config : VehicleConfig
        Vehicle constants and settings.
    window_s, hop_s : float, optional
        Window length and hop [s]; default from ``config.features``.
    recording, label : str
        Copied into every row.
    settings : WindowSettings, optional
        Algorithm settings.
    source, on_warning
        The file named in warnings and errors; where warning lines go
        (see :class:`StreamingExtractor`).

    Returns
    -------
    pandas.DataFrame
        One row per window, columns :data:`~tracksense.features.table.CONTRACT_COLUMNS`.

    Raises
    ------
    FeatureError
        A table lacks a column, or ``features.fundamental_band_hz`` lies above the measured
        IMU Nyquist frequency (one line naming it).
    """
    imu = _frame_arrays(imu_df, IMU_COLUMNS, "imu")
    motors = _frame_arrays(motors_df, MOTOR_COLUMNS, "motors")
    ex = StreamingExtractor(
        config,
        window_s,
        hop_s,
        recording=recording,
        label=label,
        settings=settings,
        source=source,
        on_warning=on_warning,
    )
    device = imu_df.get("device_t_ns", None)
    ex._append("imu", tuple(imu), device_clock_s(device))
    ex._append("motors", tuple(motors))
    cols = ex._drain(final=True)
    if ex._context is None:
        return rows_to_frame(cols if cols is not None else [])
    return ex.table(ex._finish(_rows(cols)))
