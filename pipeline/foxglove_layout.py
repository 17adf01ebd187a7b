"""The Foxglove layout of the live view (``docs/foxglove-live-layout.json``), built with the
SDK's own layout types (``foxglove.layouts``) so that its panels name the view's topics.

Regenerate the file after changing the channels::

    .venv/bin/python -m tracksense.pipeline.foxglove_layout > docs/foxglove-live-layout.json
"""

from __future__ import annotations

import json
import sys

from tracksense.pipeline.foxglove_view import TOPICS

__all__ = ["live_layout_json"]

HISTORY_S = 120.0  # seconds of the time plots' sliding window


def live_layout_json() -> str:
    """The layout as indented JSON text."""
    import foxglove.layouts as fl

    def plot(title: str, series: list[fl.PlotSeries], **config: object) -> fl.PlotPanel:
        return fl.PlotPanel(title=title, config=fl.PlotConfig(paths=series, **config))

    def timed(path: str, label: str | None = None, **kw: object) -> fl.PlotSeries:
        return fl.PlotSeries(value=path, label=label, timestamp_method="receiveTime", **kw)

    def per_class(path: str) -> fl.PlotSeries:
        # one line per class, named by the message's own labels: any model's classes
        return timed(path, dynamic_label_field="label", dynamic_value_field="value")

    sliding = {"time_window_mode": "sliding", "following_view_width": HISTORY_S}
    d, f = TOPICS["decision"], TOPICS["features"]
    filtered, raw = (
        plot(title, [per_class(f"{d}.{key}[:]")], min_y_value=0.0, max_y_value=1.0, **sliding)
        for key, title in (
            ("filtered", "Terrain probabilities after the temporal filter"),
            ("raw", "The classifier's own probabilities (per window)"),
        )
    )
    states = fl.StateTransitionsPanel(
        title="Decision",
        config=fl.StateTransitionsConfig(
            paths=[
                fl.StateTransitionsSeries(
                    value=f"{TOPICS['terrain']}.label",
                    label="terrain",
                    timestamp_method="receiveTime",
                ),
                fl.StateTransitionsSeries(
                    value=f"{TOPICS['terrain']}.reason",
                    label="reason",
                    timestamp_method="receiveTime",
                ),
            ],
            time_window_mode="sliding",
            x_axis_range=HISTORY_S,
        ),
    )
    m = TOPICS["motors"]
    currents = plot(
        "Motor currents [A] (50 Hz means; window mean)",
        [
            timed(f"{m}.current_left", "left"),
            timed(f"{m}.current_right", "right"),
            timed(f"{f}.current_mean", "window mean"),
        ],
        **sliding,
    )
    s = TOPICS["imu_spectrum"]
    spectrum = plot(
        "IMU specific force, Welch PSD of the last window [dB] vs frequency [Hz]",
        [
            timed(f"{s}.acc_z_db[:]", "z"),
            timed(f"{s}.acc_x_db[:]", "x"),
            timed(f"{s}.acc_y_db[:]", "y"),
        ],
        x_axis_val="currentCustom",
        x_axis_path=fl.PlotXAxisPath(value=f"{s}.frequency_hz[:]", enabled=True),
    )
    features = plot(
        "Window features: equivalent track B' [m], first harmonic [Hz], mu_r",
        [
            timed(f"{f}.equivalent_track", "B'"),
            timed(f"{f}.acc_h1_hz", "h1 [Hz]"),
            timed(f"{f}.mu_r", "mu_r"),
        ],
        **sliding,
    )
    log = fl.LogPanel(
        title="Stale / unknown reports", config=fl.LogConfig(topic_to_render=TOPICS["log"])
    )

    def row(*panels: object) -> fl.SplitItem:
        items = [fl.SplitItem(content=p) for p in panels]
        return fl.SplitItem(content=fl.SplitContainer(direction="row", items=items))

    layout = fl.Layout(
        content=fl.SplitContainer(
            direction="column",
            items=[row(filtered, raw, states), row(currents, spectrum), row(features, log)],
        )
    )
    return json.dumps(json.loads(layout.to_json()), indent=2) + "\n"


if __name__ == "__main__":
    sys.stdout.write(live_layout_json())
