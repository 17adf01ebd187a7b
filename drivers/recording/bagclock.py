"""The clocks of a bag's IMU and motor topics, checked on every message of each topic.

A topic is timed by its header stamps (``time_source = "header"``, when its type has a
header) or by the bag's log (receive) times. Stamps that are all 0 (a driver that never
sets them) fall back to the log times for the whole topic. What cannot be imported right
is refused in one line naming the topic, with ``time_source = "log"`` as the way out:

- a topic whose stamps mix clocks: some 0 and some not, or some far from the others'
  clock (further from their receive times than the bag lasts);
- stamps that repeat or go back (a driver stamping a burst of samples with one time):
  one time per sample is what every stream downstream needs;
- topics whose spans do not overlap (one on a device's clock from 0, one in epoch time);
- roles timed by header stamps beside roles timed by log times (a topic without header),
  or by two header clocks, where the clocks disagree by more than ``features.max_gap_s``.
"""

from __future__ import annotations

import numpy as np

from tracksense.errors import RecordingError

__all__ = ["TopicClock", "check_clocks"]

_FIX = "set time_source = \"log\" in the vehicle file's [ros] table (the bag's receive times)"


class TopicClock:
    """The times of one topic, batch after batch, decided on the whole topic.

    ``header``: time by header stamps (the topic has them and time_source is "header");
    ``span_ns``: how long the bag lasts, plus a tolerance (a stamp of the same clock as
    the others lies within it of its receive time).
    """

    def __init__(self, topic: str, *, header: bool, span_ns: int) -> None:
        self.topic, self.header, self.span = topic, header, span_ns
        self.zeros = self.stamps = 0  # header stamps 0 / not 0 so far
        self.offset: int | None = None  # median receive - stamp time of the first stamps
        self.repeats = self.backs = 0
        self._prev: int | None = None
        self.first: int | None = None  # span of the times used
        self.last: int | None = None

    @property
    def source(self) -> str:
        return "header stamps" if self.header and self.stamps else "log times"

    def times(self, cols: dict[str, np.ndarray], log_t: np.ndarray) -> np.ndarray:
        """Times (ns) of a batch of this topic's messages, in the bag's order."""
        t = log_t
        if self.header and "_sec" in cols:
            h = cols["_sec"].astype(np.int64) * 1_000_000_000 + cols["_nsec"].astype(np.int64)
            zero = h == 0
            self.zeros += int(zero.sum())
            self.stamps += int((~zero).sum())
            if self.zeros and self.stamps:
                raise RecordingError(
                    f"{self.topic}: {self.zeros} of its first {self.zeros + self.stamps} "
                    "header stamps are 0 and the others not: the topic mixes clocks; " + _FIX
                )
            if self.stamps:
                t = self._stamped(h, log_t)
        if len(t):
            lo, hi = int(t.min()), int(t.max())
            self.first = lo if self.first is None else min(self.first, lo)
            self.last = hi if self.last is None else max(self.last, hi)
        return t

    def _stamped(self, h: np.ndarray, log_t: np.ndarray) -> np.ndarray:
        lag = log_t - h
        if self.offset is None:
            self.offset = int(np.median(lag))
        far = np.abs(lag - self.offset) > self.span
        if far.any():
            k = int(np.flatnonzero(far)[0])
            raise RecordingError(
                f"{self.topic}: header stamps on two clocks: receive time - stamp is "
                f"{lag[k] / 1e9:.3f} s for {int(far.sum())} of them (the first stamped "
                f"{h[k] / 1e9:.3f} s), {self.offset / 1e9:.3f} s for the others, further apart "
                "than the bag lasts; " + _FIX
            )
        steps = np.diff(h, prepend=h[:1] if self._prev is None else [self._prev])
        if self._prev is None:
            steps = steps[1:]
        self.repeats += int((steps == 0).sum())
        self.backs += int((steps < 0).sum())
        self._prev = int(h[-1])
        return h

    def span_text(self) -> str:
        a = (self.first or 0) / 1e9
        b = (self.last or 0) / 1e9
        return f"{self.topic} ({self.source}, {a:.3f}-{b:.3f} s)"

    def check_order(self) -> None:
        """RecordingError when stamps repeat or go back (counted over the whole topic)."""
        if not (self.repeats or self.backs):
            return
        what = [
            f"{n} {word}"
            for n, word in (
                (self.repeats, "repeat the one before"),
                (self.backs, "go back in time"),
            )
            if n
        ]
        raise RecordingError(
            f"{self.topic}: of its {self.stamps} header stamps, {' and '.join(what)}: not "
            "one time per sample (a driver stamping a burst of samples with one time?); " + _FIX
        )


def check_clocks(clocks: list[TopicClock], tol_ns: int, window_ns: int) -> None:
    """The IMU's and the motor roles' topics (the IMU first) after the whole bag is read:
    each in order, their spans overlapping, header and log clocks agreeing within
    ``tol_ns`` (features.max_gap_s), so do two header clocks (either shifts the roles against
    each other alike; never more than ``window_ns`` either). RecordingError, one line, on
    the first thing wrong."""
    for clock in clocks:
        clock.check_order()
    used = [c for c in clocks if c.first is not None and c.last is not None]
    for i, a in enumerate(used):
        for b in used[i + 1 :]:
            if a.last < b.first or b.last < a.first:  # type: ignore[operator]
                raise RecordingError(
                    f"{a.span_text()} and {b.span_text()} do not overlap: not the same "
                    "clock; " + _FIX
                )
    stamped = [c for c in used if c.source == "header stamps"]
    logged = [c for c in used if c.source == "log times"]
    if len(stamped) > 1:
        lo = min(stamped, key=lambda c: c.offset or 0)
        hi = max(stamped, key=lambda c: c.offset or 0)
        apart = (hi.offset or 0) - (lo.offset or 0)
        bound = min(tol_ns, window_ns)
        if apart > bound:
            raise RecordingError(
                f"the header stamps of {lo.topic} and {hi.topic} are on clocks "
                f"{apart / 1e9:.3f} s apart (receive time - stamp {lo.offset / 1e9:.3f} and "
                f"{hi.offset / 1e9:.3f} s; more than features.max_gap_s = {bound / 1e9:g} s): "
                "the roles would be shifted against each other; " + _FIX
            )
    if stamped and logged:
        worst = max(stamped, key=lambda c: abs(c.offset or 0))
        lag = worst.offset or 0
        if abs(lag) > tol_ns:
            raise RecordingError(
                f"{worst.topic} is timed by its header stamps and {logged[0].topic} by the "
                f"bag's log times, and the two clocks disagree by {lag / 1e9:.3f} s "
                f"(features.max_gap_s = {tol_ns / 1e9:g} s): the roles would be shifted "
                "against each other; " + _FIX
            )
