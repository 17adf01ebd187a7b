"""One output of the live loop: a window's decision or a stale-stream report."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from typing import Any

__all__ = ["Decision"]


@dataclass
class Decision:
    """One output of the live loop (a window decision, or a stale-stream report).

    Times: ``t`` [s] from the stream origin (the window end for a window), ``t_ns`` the
    same instant in host ns. ``probabilities`` is the filtered posterior; ``raw_*`` the
    classifier's own output for the window (before the filter; empty when not classified).
    ``estimates``: the physics bank's physical estimates of the window under the filter's
    hypothesis posterior (``mu_r``, ``c_kpa``, ... each with ``_sigma``; NaN as None), empty
    for other classifiers.
    """

    t: float
    t_ns: int
    label: str
    probabilities: dict[str, float]
    valid: bool
    reason: str
    class_id: int
    confidence: float
    t_start: float = math.nan
    t_end: float = math.nan
    raw_label: str = ""
    raw_probabilities: dict[str, float] = field(default_factory=dict)
    detail: str = ""
    estimates: dict[str, float | str | None] = field(default_factory=dict)
    compute_s: float = math.nan  # classifier + filter wall time of this decision [s]
    compute_cpu_s: float = math.nan  # the same, CPU time of the deciding thread [s]
    features_s: float = math.nan  # feature-extraction time per window of its push [s]
    features_cpu_s: float = math.nan  # the same, CPU time of the deciding thread [s]
    last_sample_ns: int = 0  # host time of the window's last sample (0: not a window)
    # host time of the newest sample (or watermark) when the window closed, and the wall
    # clock (time.time_ns) when that data reached the classifier: latency split
    closed_ns: int = 0
    pushed_wall_ns: int = 0
    latency_s: float = math.nan  # last sample -> emitted, wall seconds (set by the runner)
    # of it (set by the runner): waiting for the data that closed the window (data time),
    # and that data's way from its time stamp to the classifier (transport, decode, queues)
    wait_s: float = math.nan
    handover_s: float = math.nan

    def as_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "t": round(self.t, 6),
            "t_ns": self.t_ns,
            "label": self.label,
            "probabilities": {k: round(v, 6) for k, v in self.probabilities.items()},
            "valid": self.valid,
            "reason": self.reason,
        }
        if math.isfinite(self.t_start):
            out["window"] = [round(self.t_start, 6), round(self.t_end, 6)]
        if self.raw_label:
            out["raw_label"] = self.raw_label
            out["raw_probabilities"] = {k: round(v, 6) for k, v in self.raw_probabilities.items()}
        if self.detail:
            out["detail"] = self.detail
        if self.estimates:
            # six significant digits: k_phi is thousands, a small p_rigid 1e-9
            out["estimates"] = {
                k: float(f"{v:.6g}") if isinstance(v, float) else v
                for k, v in self.estimates.items()
            }
        return out

    def to_json(self) -> str:
        return json.dumps(self.as_dict(), separators=(",", ":"))
