"""A CSV-layout table (a ``time`` column and signals) resampled to another rate.

Shared by the rate tests and ``benchmarks/bench_rates.py``: both rewrite BorealTC runs at
other sensor rates through scipy's anti-aliased polyphase resampler.
"""

from __future__ import annotations

from typing import Any

import numpy as np


def resample_table(df: Any, rate_hz: float) -> Any:
    """``df`` at ``rate_hz`` [Hz]: every column but ``time`` through ``resample_poly`` (a
    whole decimation factor when slowing down), ``time`` rebuilt from the first stamp."""
    import pandas as pd
    from scipy.signal import resample_poly

    t = df["time"].to_numpy(float)
    fs = 1.0 / float(np.median(np.diff(t)))
    up, down = (1, round(fs / rate_hz)) if fs > rate_hz else (round(2 * rate_hz), round(2 * fs))
    cols = {c: resample_poly(df[c].to_numpy(float), up, down) for c in df if c != "time"}
    n = len(next(iter(cols.values())))
    return pd.DataFrame({"time": t[0] + np.arange(n) / (fs * up / down), **cols})
