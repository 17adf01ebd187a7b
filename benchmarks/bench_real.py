"""Real data: BorealTC (../shared/datasets/borealtc) through the whole pipeline.

import-csv -> extract 1.7 s windows -> every classifier under both protocols (window-level
stratified 5-fold as published; 5-fold grouped by run, the honest one), per window and
with the live loop's HMM filter, beside the published numbers; then the cost of training and
predicting all three on the whole table on one core.

Reproduce: make bench-real   (or .venv/bin/python benchmarks/bench_real.py)
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
DATA = HERE.parent.parent / "shared" / "datasets" / "borealtc"
sys.path.insert(0, str(HERE))

PUBLISHED = [
    ("CNN, multi-channel spectrograms (GPU)", "window", 0.940),
    ("Mamba (GPU)", "window", 0.937),
    ("LSTM", "window", 0.82),
    ("SVM, hand features", "window", 0.80),
    ("40-line GBM reference (real-data.md)", "window", 0.965),
    ("40-line GBM reference (real-data.md)", "run", 0.864),
]

TIMING = """
import sys, time, warnings
warnings.filterwarnings("ignore")
import pandas as pd
from tracksense.config import load_vehicle_config
from tracksense.pipeline.train import CLASSIFIERS, make_classifier, training_rows
t = training_rows(pd.read_parquet(sys.argv[1]))
veh = load_vehicle_config("husky")
total = 0.0
for name in CLASSIFIERS:
    t0 = time.perf_counter()
    m = make_classifier(name, vehicle=veh).fit(t, t["label"].to_numpy())
    m.predict_proba(t)
    dt = time.perf_counter() - t0
    total += dt
    print(f"  {name:<9} train + predict {dt:6.1f} s")
print(f"  all three            {total:6.1f} s (target < 60 s)")
"""


def main() -> int:
    if not DATA.is_dir():
        print(f"skipped: {DATA} not present")
        return 0
    import warnings

    warnings.filterwarnings("ignore")
    from _common import evaluate_all, fold_seed_spread, print_table

    from tracksense.config import load_vehicle_config
    from tracksense.pipeline.extract import extract_files, write_table
    from tracksense.pipeline.import_csv import import_csv

    work = Path(tempfile.mkdtemp(prefix="tracksense-real-"))
    t0 = time.perf_counter()
    report = import_csv(DATA, layout="borealtc", vehicle="husky", out_dir=work, progress=False)
    t_import = time.perf_counter() - t0
    files = sorted(work.glob("*.mcap"))
    t0 = time.perf_counter()
    result = extract_files(files, workers=2, progress=False)
    t_extract = time.perf_counter() - t0
    table = result.table
    table_path = write_table(table, work / "features.parquet")
    valid = int(table["valid"].sum())
    print(
        f"BorealTC: {len(files)} runs imported in {t_import:.1f} s "
        f"({len(report.skipped)} skipped); {len(table)} windows of 1.7 s ({valid} valid, "
        f"{table.shape[1]} columns) extracted in {t_extract:.1f} s with 2 workers"
    )
    print("windows per class:", table[table.valid]["label"].value_counts().sort_index().to_dict())
    print("evaluating (calibration and the unknown gate fitted inside each fold) ...")
    husky = load_vehicle_config("husky")
    results = evaluate_all(table, vehicle=husky)
    print()
    print_table(results)
    print("the best classifier under other assignments of runs to folds (seed 0 above):")
    fold_seed_spread(table, "gbm", vehicle=husky)
    print()
    print("published / reference figures on the same data (window-level unless noted):")
    for name, cv, acc in PUBLISHED:
        print(f"  {name:<40} {cv:<7} {acc:.3f}")
    print()
    print("train + predict on the whole table, one core (taskset -c 0, OMP_NUM_THREADS=1):")
    env = dict(os.environ, OMP_NUM_THREADS="1")
    cmd = [sys.executable, "-c", TIMING, str(table_path)]
    if subprocess.run(["which", "taskset"], capture_output=True).returncode == 0:
        cmd = ["taskset", "-c", "0", *cmd]
    subprocess.run(cmd, check=True, env=env)
    print("reproduce: make bench-real")
    return 0


if __name__ == "__main__":
    sys.exit(main())
