"""Simulated campaign: 10 runs of 120 s per terrain, run-grouped 5-fold cross-validation.

The paper's bar (Galati & Reina 2019): over 89 % for sand and gravel, about 72 % for mud.

Reproduce: make bench-sim   (or .venv/bin/python benchmarks/bench_sim.py)
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

TARGET = {"sand": 0.89, "gravel": 0.89, "mud": 0.72}


def main() -> int:
    import warnings

    warnings.filterwarnings("ignore")
    from _common import evaluate_all, print_table

    from tracksense.config import load_vehicle_config
    from tracksense.pipeline.extract import extract_files
    from tracksense.pipeline.simulate.run import simulate_campaign

    work = Path(tempfile.mkdtemp(prefix="tracksense-sim-"))
    t0 = time.perf_counter()
    runs = simulate_campaign(
        work, runs_per_terrain=10, duration_s=120.0, seed=1, workers=2, progress=False
    )
    t_sim = time.perf_counter() - t0
    t0 = time.perf_counter()
    table = extract_files([r.path for r in runs], workers=2, progress=False).table
    print(
        f"simulated {len(runs)} runs in {t_sim:.0f} s; {len(table)} windows of 10 s "
        f"(hop 5 s) extracted in {time.perf_counter() - t0:.1f} s"
    )
    results = evaluate_all(table, vehicle=load_vehicle_config(), protocols=("run",))
    print()
    print_table(results)
    print()
    for (name, _cv), m in results.items():
        for what, per_class in (
            ("with HMM", m["per_class"]),
            ("per window", m["per_window"]["per_class"]),
        ):
            verdict = []
            for label, bar in TARGET.items():
                got = per_class[label]["recall"]
                verdict.append(f"{label} {got:.3f} {'>=' if got >= bar else '<'} {bar:.2f}")
            print(f"  {name:<9} vs the paper ({what}): " + ", ".join(verdict))
    print("reproduce: make bench-sim")
    return 0


if __name__ == "__main__":
    sys.exit(main())
