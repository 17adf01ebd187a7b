"""Warming the live classifier's path: once before data comes, and before every window end.

:func:`warm_start` runs synthetic windows through a throwaway extractor and the gate, model
and a copy of the filter on their rows, so that the first window does not pay for lazy
imports and first-call caches. :class:`WindowWarmer` repeats a small part of that shortly
before each window end (the live runner calls it from the classifier thread): a throwaway
feature extraction on synthetic arrays made once and a throwaway decision on the last
window's features, so that the window's own work finds its code and data in the caches.
On a quiet machine the hop between two windows leaves them cold (the decision's CPU p99
1.30 ms quiet, 0.58 ms under load, where the caches stay busy with the same libraries).
Nothing either computes is kept: the live objects' state is not touched (the filter
updated is a copy), and the caches they fill (the gate's per-NaN-pattern precisions, FFT
plans) hold values that do not depend on who filled them.
"""

from __future__ import annotations

import contextlib
import copy
import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from tracksense.features.window_warm import FeatureWarmer
    from tracksense.pipeline.live_core import LiveClassifier

__all__ = [
    "MAX_RATE_RATIO",
    "REHEARSALS",
    "USUAL_NAN_GROUPS",
    "WindowWarmer",
    "warm_gate",
    "warm_start",
]

# A measured rate above this many times the vehicle file's: no feature warm-up at it
MAX_RATE_RATIO = 2.0
# Throwaway decisions before data comes: more than the calls after which CPython (3.11+)
# specializes a function's bytecode (8)
REHEARSALS = 12

# Feature families a valid window often lacks, by its manoeuvre: no turn long enough (no
# equivalent track), no straight run (no mu_R), no current peak. Their NaN patterns are
# warmed in the gate before the first window.
USUAL_NAN_GROUPS = (
    ("equivalent_track", "equivalent_track_var"),
    ("mu_r",),
    ("current_peak_height",),
)


def warm_gate(clf: LiveClassifier) -> None:
    """Fill the gate's per-NaN-pattern cache with the patterns valid windows usually have
    (each combination of :data:`USUAL_NAN_GROUPS`): a pattern's first window would pay
    ~0.3-0.5 ms for its marginal precisions. Only timing changes."""
    if clf.gate is None:
        return
    names = list(clf.gate.feature_names)
    groups = [[names.index(c) for c in g if c in names] for g in USUAL_NAN_GROUPS]
    groups = [g for g in groups if g]
    for mask in range(1 << len(groups)):
        x = np.zeros(len(names))
        for j, g in enumerate(groups):
            if mask >> j & 1:
                x[g] = math.nan
        with contextlib.suppress(Exception):  # real windows report a broken gate
            clf.gate_unknown(x)


def warm_start(clf: LiveClassifier) -> None:
    """Before data arrives: synthetic windows through a throwaway extractor, and the gate,
    the runtime model and a copy of the filter on their rows and on an all-NaN row."""
    from tracksense.features.warm_start import preload, warm_window

    preload()
    rows: list[dict[str, Any]] = []
    with contextlib.suppress(Exception):  # a config that fails fails on real data too
        rows = warm_window(clf.config, clf.extractor.window_s, clf.extractor.hop_s)
    warm_gate(clf)
    for row in rows:
        if clf.gate is not None:
            names = clf.gate.feature_names
            with contextlib.suppress(Exception):
                clf.gate_unknown(np.fromiter((row.get(c, math.nan) for c in names), float))
    if clf.runtime is None:
        return
    scratch = copy.deepcopy(clf.filter)
    xs = [np.fromiter((r.get(c, math.nan) for c in clf.features), float) for r in rows]
    for x in [*xs, np.full(len(clf.features), math.nan), np.zeros(len(clf.features))]:
        with contextlib.suppress(Exception):  # real windows report it
            scratch.update([math.exp(v) for v in clf.runtime.log_proba_row(x)], True)
    # the whole decision path, its record and bookkeeping included, past the calls after
    # which CPython specializes a function's bytecode: the first window ran it unspecialized
    # (decision CPU p99 set by that window, its part outside gate/model/filter ~3x)
    for k in range(REHEARSALS if rows else 0):
        for gated in (True, False):  # the gate's verdict on the row, and a classified row
            with contextlib.suppress(Exception):
                clf.rehearse(rows[k % len(rows)], gated=gated)


class WindowWarmer:
    """A throwaway window of the live path, run shortly before each window end.

    :meth:`run`: the window feature code on synthetic data at the streams' rates (made
    once, :class:`~tracksense.features.window_warm.FeatureWarmer`), then the gate, the
    runtime model and a copy of the filter on the last classified window's features (the
    synthetic window's before one). Its caller holds the classifier's lock: the runtime
    model computes in preallocated arrays.

    Parameters
    ----------
    clf : LiveClassifier
    """

    def __init__(self, clf: LiveClassifier) -> None:
        from tracksense.features.window_warm import FeatureWarmer

        self.clf = clf
        cfg = clf.config
        ex = clf.extractor
        self.features: FeatureWarmer | None = FeatureWarmer(
            cfg, ex.window_s, cfg.sensors.imu_rate_hz, cfg.sensors.motor_rate_hz, ex.settings
        )
        self._rates = (cfg.sensors.imu_rate_hz, cfg.sensors.motor_rate_hz)
        self._scratch = copy.deepcopy(clf.filter) if clf.runtime is not None else None
        self._before = np.zeros(len(clf.features))  # decided on before the first window
        self.runs = 0

    def _features_at(self, rates: tuple[float, float]) -> FeatureWarmer | None:
        # a rate far above nominal is a badly measured one (a bursty host-stamped stream):
        # its synthetic window would outgrow the real one, whose samples are the real ones
        cfg, ex = self.clf.config, self.clf.extractor
        nominal = (cfg.sensors.imu_rate_hz, cfg.sensors.motor_rate_hz)
        if any(not (r <= MAX_RATE_RATIO * n) for r, n in zip(rates, nominal, strict=True)):
            return None
        from tracksense.features.window_warm import FeatureWarmer

        try:
            return FeatureWarmer(cfg, ex.window_s, *rates, ex.settings)
        except Exception:  # a warm-up only changes timing, never the run
            return None

    def run(self, stop: Callable[[], bool] | None = None) -> None:
        """One throwaway feature extraction and decision (errors are the real windows' to
        report); the decision part not when ``stop()`` says the window's data came."""
        self.runs += 1
        clf = self.clf
        rates = clf.measured_rates()
        if rates is not None and rates != self._rates:  # the window's sizes follow them
            self._rates = rates
            self.features = self._features_at(rates)
        if self.features is not None:
            with contextlib.suppress(Exception):
                cols = self.features.run()
                if clf.last_x is None:  # before the first window: the synthetic one's
                    # features (a window's NaN pattern and tree paths, not all-zero ones)
                    self._before = clf.model_row({k: v[0] for k, v in cols.items()})
        if stop is not None and stop():
            return
        x = clf.last_x if clf.last_x is not None else self._before
        with contextlib.suppress(Exception):
            if clf.gate is not None:
                names = clf.gate.feature_names
                clf.gate_unknown(x if names == clf.features else np.zeros(len(names)))
            if clf.runtime is not None and self._scratch is not None:
                proba = [math.exp(v) for v in clf.runtime.log_proba_row(x)]
                self._scratch.update(proba, True)
