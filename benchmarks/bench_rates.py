"""Cost of measured sample rates on the live hot path.

The streaming extractor looks up each stream's measured rate for every window it computes
(``StreamRate.at``). Measured side by side in one run, per window of the bundled vehicle's
live settings, on its nominal-rate synthetic streams pushed block by block as the live loop
does:

1. the rate lookup of both streams once their rate is fixed (after the first 256 intervals;
   target: a few microseconds);
2. the same before it is fixed (a median over the intervals seen so far; first windows only);
3. the whole feature extraction of one window (``push_imu``/``push_motors`` that complete
   a window), for scale (the live loop's budget is ~1 ms per decision for the classifier).

With ``--real``: the BorealTC data set (../shared/datasets/borealtc) as recorded and
resampled (scipy.signal.resample_poly, anti-aliased) to IMU 50 Hz and motors 15 Hz, both
imported with the bundled ``husky`` file and extracted in 1.7 s windows: windows, valid
windows, windows valid as recorded but not at the other rates, warning lines.

Reproduce: .venv/bin/python benchmarks/bench_rates.py [--vehicle maxxii] [--repeat 2000]
[--real]
"""

from __future__ import annotations

import argparse
import logging
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

BOREAL = Path(__file__).resolve().parents[2] / "shared" / "datasets" / "borealtc"


def _per_call_us(fn: object, repeat: int) -> float:
    """Median of 5 batches of ``repeat`` calls, microseconds per call."""
    times = []
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(repeat):
            fn()  # type: ignore[operator]
        times.append((time.perf_counter() - t0) / repeat * 1e6)
    return statistics.median(times)


def _resampled_copy(src: Path, dst: Path, imu_hz: float, motor_hz: float) -> None:
    """Every run of a BorealTC-layout folder, resampled to the given rates (same layout)."""
    import sys

    import pandas as pd

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    from csv_resample import resample_table

    for cls in sorted(p for p in src.iterdir() if p.is_dir()):
        (dst / cls.name).mkdir(parents=True)
        for f in sorted(cls.glob("*.csv")):
            rate = imu_hz if f.name.startswith("imu") else motor_hz
            resample_table(pd.read_csv(f), rate).to_csv(dst / cls.name / f.name, index=False)


def _real(imu_hz: float = 50.0, motor_hz: float = 15.0) -> None:
    """BorealTC as recorded and at other rates, side by side."""
    from tracksense.pipeline.extract import extract_files
    from tracksense.pipeline.import_csv import import_csv

    lines: list[str] = []

    class _Keep(logging.Handler):
        def emit(self, record: logging.LogRecord) -> None:
            lines.append(record.getMessage())

    logging.getLogger("tracksense.features").addHandler(_Keep(logging.WARNING))
    tables = {}
    with tempfile.TemporaryDirectory() as tmp:
        resampled = Path(tmp) / "resampled"
        _resampled_copy(BOREAL, resampled, imu_hz, motor_hz)
        for name, src in (("recorded", BOREAL), ("resampled", resampled)):
            out = Path(tmp) / name
            import_csv(src, vehicle="husky", out_dir=out, progress=False)
            before = len(lines)
            result = extract_files(
                sorted(out.glob("*.mcap")), window_s=1.7, hop_s=1.7, progress=False
            )
            tables[name] = (result.table, len(lines) - before)
    (a, wa), (b, wb) = tables["recorded"], tables["resampled"]
    both = a.merge(b, on=["recording", "t_start"], how="left", suffixes=("", "_b"))
    lost = int((both["valid"] & ~both["valid_b"].fillna(False).astype(bool)).sum())
    print(
        f"\nBorealTC, bundled husky file, 1.7 s windows: recorded vs IMU {imu_hz:g} Hz / "
        f"motors {motor_hz:g} Hz"
    )
    print(f"{'':<40}{'recorded':>12}{'resampled':>12}")
    print(f"{'windows':<40}{len(a):>12}{len(b):>12}")
    print(f"{'valid windows':<40}{int(a['valid'].sum()):>12}{int(b['valid'].sum()):>12}")
    print(f"{'valid as recorded, invalid resampled':<40}{'':>12}{lost:>12}")
    print(f"{'warning lines':<40}{wa:>12}{wb:>12}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--vehicle", default="maxxii")
    parser.add_argument("--repeat", type=int, default=2000)
    parser.add_argument("--real", action="store_true", help="also BorealTC at other rates")
    args = parser.parse_args()

    from tracksense.config import load_vehicle_config
    from tracksense.features.rates import RATE_INTERVALS, StreamRate
    from tracksense.features.warm_start import preload
    from tracksense.features.windows import StreamingExtractor

    config = load_vehicle_config(args.vehicle)
    fi, fm = config.sensors.imu_rate_hz, config.sensors.motor_rate_hz
    window, hop = config.features.window_s, config.features.hop_s
    frozen = {s: StreamRate(s, r, s) for s, r in (("imu", fi), ("motors", fm))}
    early = {s: StreamRate(s, r, s) for s, r in (("imu", fi), ("motors", fm))}
    for s, r in (("imu", fi), ("motors", fm)):
        frozen[s].add(np.arange(RATE_INTERVALS + 1) / r)
        early[s].add(np.arange(RATE_INTERVALS // 2) / r)
    end_late = np.array([10 * RATE_INTERVALS / min(fi, fm)])
    end_early = np.array([0.5 * RATE_INTERVALS / max(fi, fm)])
    lookup_frozen = _per_call_us(lambda: [r.at(end_late) for r in frozen.values()], args.repeat)
    lookup_early = _per_call_us(lambda: [r.at(end_early) for r in early.values()], args.repeat)

    # whole windows: synthetic streams at the nominal rates, 0.5 s blocks as the live loop
    preload()
    duration = 40 * hop + window
    rng = np.random.default_rng(0)
    ti, tm = np.arange(0.0, duration, 1 / fi), np.arange(0.0, duration, 1 / fm)
    imu = rng.normal(0.0, 0.1, (6, ti.size))
    imu[2] += 9.81
    mot = np.vstack([5 + rng.normal(0, 0.3, (2, tm.size)), np.full((2, tm.size), 0.75)])
    ex = StreamingExtractor(config)
    per_window: list[float] = []
    for t0 in np.arange(0.0, duration, 0.5):
        si, sm = (ti >= t0) & (ti < t0 + 0.5), (tm >= t0) & (tm < t0 + 0.5)
        start = time.perf_counter()
        rows = ex.push_imu(ti[si], *imu[:, si]) + ex.push_motors(tm[sm], *mot[:, sm])
        if rows:
            per_window.append((time.perf_counter() - start) / len(rows) * 1e3)
    extraction = statistics.median(per_window[3:])  # after the first windows (caches)

    print(f"{'figure':<58}{'measured':>14}")
    print(f"{'rate lookup, both streams, rate fixed (per window)':<58}{lookup_frozen:>11.1f} us")
    print(f"{'rate lookup, both streams, first intervals':<58}{lookup_early:>11.1f} us")
    print(f"{'feature extraction of one window, median':<58}{extraction:>11.2f} ms")
    print(f"{'lookup share of a window once fixed':<58}{lookup_frozen / (extraction * 1e3):>13.2%}")
    print(f"vehicle {args.vehicle}: IMU {fi:g} Hz, motors {fm:g} Hz, window {window:g} s")
    if args.real:
        if not BOREAL.is_dir():
            raise SystemExit(f"{BOREAL}: no BorealTC data set")
        _real()
    real = " --real" if args.real else ""
    print(f"reproduce: .venv/bin/python benchmarks/bench_rates.py --vehicle {args.vehicle}{real}")


if __name__ == "__main__":
    main()
