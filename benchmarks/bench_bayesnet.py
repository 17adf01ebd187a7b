"""The Bayesian network on runs it has not seen: before and after the grouped selection.

"before" is the network ``make_classifier("bayesnet")`` built until now: tree-augmented over
the 30 inputs of highest mutual information with the terrain on windows, 8 quantile bins
each, BDeu strength 5. "now" is the same call today: inputs, bins per input and BDeu
strength per node chosen by the naive network's log-loss on inner folds grouped by run,
tree edges kept only where those folds gain. (Letting the bins go to 16 instead of 8 gave
0.809 against 0.803 per window on BorealTC, uncalibrated, and 0.923 against 0.929 on the
simulated campaign: not kept as a variant.)

Each variant goes through the very code of ``tracksense evaluate --classifier bayesnet
--cv run --temporal hmm`` (calibration, gate and filter fitted inside each training fold):

- BorealTC (../shared/datasets/borealtc), 1.7 s windows, husky, 5 folds grouped by run;
- a simulated campaign, 8 runs x 120 s per terrain, 5 folds grouped by run;
- ``--only small``: issue 12's small-campaign live schedule (``bench_generalise.py --only
  small``: trained on 4 x 120 s per terrain, ``asphalt:40,sand:40,gravel:40,mud:40`` replayed
  over 6 seeds) with each variant.

Reproduce: .venv/bin/python benchmarks/bench_bayesnet.py [--only boreal|sim|small]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
import warnings
from collections.abc import Callable
from contextlib import contextmanager
from pathlib import Path
from typing import Any
from unittest import mock

HERE = Path(__file__).resolve().parent
DATA = HERE.parent.parent / "shared" / "datasets" / "borealtc"
sys.path.insert(0, str(HERE))

BEFORE = dict(
    structure="tan", n_bins=8, max_features=30, selection="mi", equivalent_sample_size=5.0
)
NOW = dict(structure="tan", n_bins=8, max_features=30)
VARIANTS: dict[str, dict[str, Any]] = {"before": BEFORE, "now": NOW}


@contextmanager
def bayesnet_as(params: dict[str, Any]) -> Any:
    """``make_classifier("bayesnet")`` builds the network of ``params`` (wrapped as it wraps
    its own), for every caller of the pipeline, inside the block."""
    from tracksense.classifiers.bayesnet import BayesNetClassifier
    from tracksense.pipeline import train

    original: Callable[..., Any] = train.make_classifier

    def make(name: str, **kw: Any) -> Any:
        if name != "bayesnet":
            return original(name, **kw)
        from tracksense.classifiers.calibration import TemperatureScaledClassifier
        from tracksense.config import load_vehicle_config

        model = BayesNetClassifier(features=kw.get("features") or "full", **params)
        if not kw.get("calibrated", True):
            return model
        dwell = (kw.get("vehicle") or load_vehicle_config()).classification.terrain_dwell_s
        return TemperatureScaledClassifier(
            model, group_split=kw.get("calibrate_for", "run") == "run", dwell_s=dwell
        )

    with mock.patch.object(train, "make_classifier", make):
        yield


def run_grouped(name: str, table: Any, vehicle: Any) -> None:
    """Window / decision, ECE of both and unknown, each variant, 5 folds grouped by run."""
    from tracksense.pipeline.cross_validation import evaluate_table

    print(f"{name}: {table['recording'].nunique()} runs, {len(table)} windows; "
          "bayesnet --cv run --temporal hmm, 5 folds")  # fmt: skip
    print(f"  {'variant':<14}{'window':>8}{'decision':>10}{'ECE win':>9}{'ECE dec':>9}"
          f"{'unknown':>9}{'wall s':>8}")  # fmt: skip
    for label, params in VARIANTS.items():
        t0 = time.perf_counter()
        with bayesnet_as(params):
            m = evaluate_table(table, "bayesnet", cv="run", folds=5, vehicle=vehicle,
                               temporal="hmm")  # fmt: skip
        pw = m["per_window"]
        print(f"  {label:<14}{pw['accuracy']:>8.3f}{m['accuracy']:>10.3f}{pw['ece']:>9.3f}"
              f"{m['ece']:>9.3f}{m['unknown']['fraction']:>9.3f}"
              f"{time.perf_counter() - t0:>8.0f}", flush=True)  # fmt: skip


def small_campaign() -> None:
    """Issue 12's small-campaign live schedule, with each variant."""
    import bench_generalise

    for label, params in VARIANTS.items():
        print(f"--- {label}: {params}", flush=True)
        with bayesnet_as(params), mock.patch.object(sys, "argv", ["x", "--only", "small"]):
            bench_generalise.main()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", choices=("boreal", "sim", "small"), help="one family")
    args = ap.parse_args()
    warnings.filterwarnings("ignore")
    from tracksense.config import load_vehicle_config
    from tracksense.pipeline.extract import extract_files

    t0 = time.perf_counter()
    work = Path(tempfile.mkdtemp(prefix="tracksense-bn-"))
    if args.only in (None, "boreal"):
        if DATA.is_dir():
            from tracksense.pipeline.import_csv import import_csv

            out = work / "borealtc"
            import_csv(DATA, layout="borealtc", vehicle="husky", out_dir=out, progress=False)
            table = extract_files(sorted(out.glob("*.mcap")), workers=2, progress=False).table
            run_grouped("BorealTC", table, load_vehicle_config("husky"))
        else:
            print(f"BorealTC skipped: {DATA} not present")
    if args.only in (None, "sim"):
        from tracksense.pipeline.simulate.run import simulate_campaign

        runs = simulate_campaign(
            work / "camp", runs_per_terrain=8, duration_s=120.0, seed=7, workers=2,
            progress=False,
        )  # fmt: skip
        table = extract_files([r.path for r in runs], workers=2, progress=False).table
        run_grouped("simulated campaign 8 x 120 s per terrain", table, load_vehicle_config())
    if args.only in (None, "small"):
        small_campaign()
    print(f"total {time.perf_counter() - t0:.0f} s")
    print("reproduce: .venv/bin/python benchmarks/bench_bayesnet.py")
    return 0


if __name__ == "__main__":
    sys.exit(main())
