"""Physics-hypothesis classifier: ablations, operating-point shift, zero-shot, parameter
recovery on the simulator, and BorealTC run-grouped, side by side with the BN and the GBM.

Simulated campaigns (random scenario, 120 s runs; cached in /tmp/tracksense-bench-physics):
- ``mixed``: 8 runs per terrain, the default speeds (0.3-0.8 m/s) and payloads (0-6 kg);
- ``slow_light``: 6 runs per terrain, every track at 0.2-0.5 m/s, payload 0-3 kg;
- ``fast_heavy``: 6 runs per terrain, every track at 0.55 m/s up to 95 % of the motors' no-load
  track speed (0.70 m/s for the bundled vehicle; faster is not reachable), payload 8-14 kg.
The payload is the operator's declared load (``payload_kg`` column), an input of the
operating point like speed and grade.

Reproduce: make bench-physics   (or .venv/bin/python benchmarks/bench_physics.py; one part:
``--only zero,shift`` of ablation, shift, zero, recovery, real; ``--help``)
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
CACHE = Path("/tmp/tracksense-bench-physics")
BOREAL = HERE.parent.parent / "shared" / "datasets" / "borealtc"
RUN_S = 120.0


def _top_speed() -> float:
    """The fastest track speed the bundled vehicle's motors reach [m/s]: 95 % of the
    no-load speed at the nominal battery voltage (V / k_t / N r; the simulated battery and
    motor temperature move it by a few %). A command above it is not run (the motors
    saturate): the fast campaign stays below it."""
    from tracksense.config import load_vehicle_config
    from tracksense.plausibility import no_load_speed_m_s

    return round(0.95 * no_load_speed_m_s(load_vehicle_config()), 2)


CAMPAIGNS: dict[str, dict[str, Any]] = {
    "mixed": {"runs": 8, "seed": 1, "speed_range": None, "payload_kg": None},
    "slow_light": {"runs": 6, "seed": 2, "speed_range": (0.2, 0.5), "payload_kg": (0.0, 3.0)},
    "fast_heavy": {"runs": 6, "seed": 3, "speed_range": (0.55, _top_speed()),
                   "payload_kg": (8.0, 14.0)},
}  # fmt: skip


def campaign_table(name: str) -> Any:
    """Feature table of one simulated campaign (cached), with ``payload_kg`` per window."""
    import pandas as pd

    spec = CAMPAIGNS[name]
    folder = CACHE / name
    # the vehicle file simulated is part of the key: a changed file (its motors' no-load
    # speed, say) is a different campaign, not the cached one
    import hashlib

    from tracksense.config import load_vehicle_config

    vehicle = hashlib.sha256(load_vehicle_config().toml_text.encode()).hexdigest()[:16]
    key = json.dumps({**spec, "run_s": RUN_S, "vehicle": vehicle}, sort_keys=True)
    table_path, truth_path = folder / "features.parquet", folder / "truth.json"
    if table_path.exists() and truth_path.exists():
        cached = json.loads(truth_path.read_text())
        if cached.get("key") == key:
            return pd.read_parquet(table_path)
    # the simulator and the extractor only when the cache misses
    from tracksense.pipeline.extract import extract_files, write_table
    from tracksense.pipeline.simulate.run import simulate_campaign

    runs = simulate_campaign(
        folder,
        runs_per_terrain=spec["runs"],
        duration_s=RUN_S,
        seed=spec["seed"],
        scenario="random",
        workers=2,
        keep_raw=False,
        progress=False,
        speed_range=spec["speed_range"],
        payload_kg=spec["payload_kg"],
    )
    table = extract_files([r.path for r in runs], workers=2, progress=False).table
    truth = {r.path.stem: r.truth for r in runs}
    table["payload_kg"] = table["recording"].map(lambda rec: truth[str(rec)]["payload_kg"])
    write_table(table, table_path)
    truth_path.write_text(json.dumps({"key": key, "runs": truth}))
    return table


def campaign_truth(name: str) -> dict[str, Any]:
    campaign_table(name)
    return json.loads((CACHE / name / "truth.json").read_text())["runs"]


PHYS4 = ("mu_r", "current_mean", "equivalent_track", "acc_h1_db")
FOLDS = 4


def _rows(table: Any) -> Any:
    ok = table["valid"].to_numpy(bool) & (table["label"].astype(str).str.len() > 0)
    if "label_mixed" in table.columns:
        ok &= ~table["label_mixed"].to_numpy(bool)
    return table[ok].reset_index(drop=True)


def _renamed(table: Any, columns: tuple[str, ...]) -> tuple[Any, list[str]]:
    """The same columns under other names: no forward model applies to them."""
    names = {c: f"{c}__plain" for c in columns}
    return table.rename(columns=names), list(names.values())


def models(vehicle: Any) -> dict[str, Any]:
    """Factories of the compared classifiers (uncalibrated, no gate: the ablation's terms)."""
    from tracksense.classifiers.physics import PhysicsHypothesisClassifier
    from tracksense.pipeline.train import PHYSICS_FEATURES, make_classifier

    full = list(PHYSICS_FEATURES)
    return {
        "physics (4 channels)": lambda: PhysicsHypothesisClassifier(
            vehicle, features=list(PHYS4), vibration_bands=False
        ),
        "physics (train set, 11)": lambda: PhysicsHypothesisClassifier(vehicle, features=full),
        # literature priors; only the running gear calibrated, on the train set's asphalt
        "physics zero-shot (4)": lambda: PhysicsHypothesisClassifier(vehicle, calibrate=False),
        "gbm": lambda: make_classifier("gbm", vehicle=vehicle, calibrated=False),
        "bayesnet": lambda: make_classifier("bayesnet", vehicle=vehicle, calibrated=False),
    }


def _filtered_accuracy(result: Any, rows: Any, kappa: float) -> float:
    import numpy as np

    from tracksense.classifiers.evaluation import filter_decisions

    f = filter_decisions(result, rows, np.ones(len(rows), bool), p_stay=0.97, kappa=kappa)
    return float((f.y_pred == f.y_true).mean())


def cross_val(make: Any, rows: Any, *, kappa: float = 2.0) -> tuple[float, float]:
    """Run-grouped accuracy per window, and with the model's own filter (physics: its
    recursion; others: the HMM), out of fold."""
    from tracksense.classifiers.evaluation import cross_validate_classifier

    r = cross_validate_classifier(make, rows, cv="run", folds=FOLDS, seed=0)
    return float((r.y_pred == r.y_true).mean()), _filtered_accuracy(r, rows, kappa)


def train_test(make: Any, train: Any, test: Any, *, kappa: float = 2.0) -> tuple[float, float]:
    """Accuracy on ``test`` of a model fitted on ``train``: per window and filtered."""
    import numpy as np

    from tracksense.classifiers.temporal import filter_runs, make_filter, physics_model_of

    est = make().fit(train, train["label"].to_numpy())
    y = test["label"].to_numpy()
    per_window = float((est.predict(test) == y).mean())
    filt = make_filter(est, p_stay=0.97, kappa=kappa)
    if physics_model_of(est) is not None:
        E = filt.batch_evidence(None, test)
    else:
        E = filt.batch_evidence(est.predict_proba(test))
    post = filter_runs(
        filt, E, np.ones(len(test), bool), test["recording"].to_numpy(), test["t_start"].to_numpy()
    )
    return per_window, float((np.asarray(filt.classes)[post.argmax(axis=1)] == y).mean())


def _line(name: str, pair: tuple[float, float], note: str = "") -> None:
    print(f"  {name:<44}{pair[0]:>9.3f}{pair[1]:>10.3f}  {note}", flush=True)


def _header(title: str) -> None:
    print(f"\n{title}\n  {'':<44}{'window':>9}{'filtered':>10}")


def ablations(rows: Any, vehicle: Any) -> dict[str, tuple[float, float]]:
    from tracksense.classifiers.physics import PhysicsHypothesisClassifier
    from tracksense.pipeline.train import PHYSICS_FEATURES

    _header(f"1. ablations, simulated campaign 'mixed', {FOLDS}-fold run-grouped")
    out: dict[str, tuple[float, float]] = {}
    plain, plain4 = _renamed(rows, PHYS4)
    four = {"vibration_bands": False}  # the 4 channels alone, no IMU band powers
    out["physics"] = cross_val(lambda: PhysicsHypothesisClassifier(vehicle, **four), rows)
    _line("physics: 4 channels, forward models", out["physics"])
    out["plain"] = cross_val(
        lambda: PhysicsHypothesisClassifier(vehicle, features=plain4, **four), plain
    )
    _line("same 4 columns, no physics (class Gaussians)", out["plain"])
    out["rigid"] = cross_val(
        lambda: PhysicsHypothesisClassifier(vehicle, soil_model="rigid", **four), rows
    )
    _line("Bekker and Janosi-Hanamoto removed (rigid laws)", out["rigid"])
    out["no_discrepancy"] = cross_val(
        lambda: PhysicsHypothesisClassifier(vehicle, model_discrepancy=False, **four), rows
    )
    _line("physics without its model discrepancy", out["no_discrepancy"])
    full = list(PHYSICS_FEATURES)
    out["physics11"] = cross_val(lambda: PhysicsHypothesisClassifier(vehicle, features=full), rows)
    _line("physics: train's 11 columns + band powers", out["physics11"])
    plain_full, names = _renamed(rows, PHYS4)
    others = [c for c in full if c not in PHYS4]
    out["plain11"] = cross_val(
        lambda: PhysicsHypothesisClassifier(vehicle, features=names + others), plain_full
    )
    _line("the same columns, no physics", out["plain11"])
    for name in ("gbm", "bayesnet"):
        out[name] = cross_val(models(vehicle)[name], rows)
        _line(name, out[name])
    gain = 100 * (out["physics"][0] - out["plain"][0])
    print(f"  physics - no physics (4 channels, per window): {gain:+.1f} points (target >= +5)")
    return out


def operating_point_shift(train: Any, test: Any, vehicle: Any) -> dict[str, Any]:
    _header(
        "2. operating-point shift: train 'slow_light' (tracks <= 0.5 m/s, payload 0-3 kg), "
        "test 'fast_heavy' (> 0.55 m/s, 8-14 kg);\n  in-domain = run-grouped on 'fast_heavy'"
    )
    out = {}
    for name, make in models(vehicle).items():
        shifted = train_test(make, train, test)
        inside = cross_val(make, test)
        lost = 100 * (inside[0] - shifted[0])
        out[name] = {"shifted": shifted, "in_domain": inside, "lost": lost}
        _line(f"{name}: shifted", shifted, f"in-domain {inside[0]:.3f}: {lost:+.1f} points lost")
    return out


def zero_shot(rows: Any, vehicle: Any) -> dict[str, tuple[float, float]]:
    from tracksense.classifiers.physics import PhysicsHypothesisClassifier

    _header("3. zero-shot on 'mixed' (literature priors, no terrain label fitted), run-grouped")
    out = {}
    out["gear on asphalt"] = cross_val(
        lambda: PhysicsHypothesisClassifier(vehicle, calibrate=False), rows
    )
    _line("priors; running gear calibrated on asphalt", out["gear on asphalt"])
    out["uncalibrated"] = cross_val(
        lambda: PhysicsHypothesisClassifier(vehicle, calibrate=False, calibrate_vehicle=False),
        rows,
    )
    _line("priors; running gear uncalibrated (config)", out["uncalibrated"])
    return out


def parameter_recovery(train: Any, test: Any, truth: dict[str, Any], vehicle: Any) -> Any:
    """Fit on one campaign, estimate each run of another; compare with the simulator."""

    from tracksense.classifiers import soil_priors
    from tracksense.classifiers.physics import PhysicsHypothesisClassifier

    print("\n4. parameter recovery: fitted on 'mixed', per-run estimates of 'fast_heavy' runs")
    print("   (mean over the terrain's runs of estimate +/- its sigma; |err| relative to truth)")
    est = PhysicsHypothesisClassifier(vehicle).fit(train, train["label"].to_numpy())
    runs = est.estimate_runs(test)
    bank = {h.name: h for h in soil_priors.literature_hypotheses()}
    runs["true_label"] = [str(rec).rsplit("_", 1)[0] for rec in runs["recording"]]
    for q, key in (("mu_r", "mu_total"), ("mu_ground", "mu_ground")):
        runs[f"{q}_true"] = [
            truth[str(rec)]["terrains"][lab][key]
            for rec, lab in zip(runs["recording"], runs["true_label"], strict=True)
        ]
        runs[f"{q}_err"] = (runs[q] - runs[f"{q}_true"]) / runs[f"{q}_true"]
    print(
        f"  {'terrain':<8}{'mu_R total':>15}{'truth':>7}{'|err|':>7}{'<=20%':>6}"
        f"{'mu_R ground':>15}{'truth':>7}{'|err|':>7}{'<=20%':>6}"
        f" {'c kPa':>13} {'phi deg':>12} {'k_phi':>15}  in range; simulator"
    )
    summary = {}
    for lab, g in runs.groupby("true_label"):
        t = truth[str(g["recording"].iloc[0])]["terrains"][lab]
        cells, flags = [], []
        for q, key in (("c_kpa", "c"), ("phi_deg", "phi_deg"), ("k_phi", "k_phi")):
            soil = g[g[q].notna()]
            if soil.empty:
                cells.append("-")
                continue
            cells.append(f"{soil[q].mean():.3g}+/-{soil[q + '_sigma'].mean():.2g}")
            inside = [
                bank[h].range_of(key)[0] <= v <= bank[h].range_of(key)[1]
                for h, v in zip(soil["hypothesis"], soil[q], strict=True)
            ]
            flags.append(f"{key} {sum(inside)}/{len(inside)}")
        row = {}
        line = f"  {lab:<8}"
        for q in ("mu_r", "mu_ground"):
            err = g[f"{q}_err"].abs()
            row[q] = {"abs_err": float(err.mean()), "within_20": float((err <= 0.2).mean())}
            line += (
                f"{g[q].mean():>8.3f}+/-{g[q + '_sigma'].mean():.3f}{g[q + '_true'].mean():>7.3f}"
                f"{err.mean():>7.0%}{(err <= 0.2).mean():>6.0%}"
            )
        sim = (
            "rigid"
            if t["rigid"]
            else f"c {t['c_kpa']:.2g}, phi {t['phi_deg']:.0f}, k_phi {t['k_phi']:.0f}"
        )
        print(
            f"{line} {cells[0]:>13} {cells[1]:>12} {cells[2]:>15}  {', '.join(flags) or '-'}; {sim}"
        )
        summary[lab] = row
    decided = float((runs["label"] == runs["true_label"]).mean())
    print(f"  run decisions of estimate_runs: {decided:.3f} correct ({len(runs)} runs)")
    return summary


def boreal_table() -> Any:
    """BorealTC feature table (imported and extracted once, cached)."""
    import pandas as pd

    from tracksense.pipeline.extract import extract_files, write_table
    from tracksense.pipeline.import_csv import import_csv

    folder = CACHE / "borealtc"
    path = folder / "features.parquet"
    if path.exists():
        return pd.read_parquet(path)
    import_csv(BOREAL, layout="borealtc", vehicle="husky", out_dir=folder, progress=False)
    table = extract_files(sorted(folder.glob("*.mcap")), workers=2, progress=False).table
    write_table(table, path)
    return table


def borealtc() -> dict[str, Any] | None:
    """Run-grouped 5-fold as evaluate runs it: calibrated, gated, decided by the model's
    own filter (physics: its recursion); plus the ablation of the physics channels."""
    if not BOREAL.is_dir():
        print(f"\n5. BorealTC: skipped ({BOREAL} not present)")
        return None
    from tracksense.classifiers.physics import PhysicsHypothesisClassifier
    from tracksense.config import load_vehicle_config
    from tracksense.pipeline.cross_validation import evaluate_table

    husky = load_vehicle_config("husky")
    table = boreal_table()
    print(f"\n5. BorealTC ({table['recording'].nunique()} runs), 5-fold run-grouped, evaluate")
    print(f"  {'':<20}{'acc/window':>11}{'acc/decision':>13}{'ECE/window':>11}{'ECE/decision':>13}")
    out: dict[str, Any] = {}
    for name in ("physics", "bayesnet", "gbm"):
        m = evaluate_table(table, name, cv="run", folds=5, vehicle=husky, temporal="hmm")
        pw = m["per_window"]
        out[name] = (pw["accuracy"], m["accuracy"], pw["ece"], m["ece"])
        print(f"  {name:<20}{out[name][0]:>11.3f}{out[name][1]:>13.3f}{out[name][2]:>11.3f}"
              f"{out[name][3]:>13.3f}", flush=True)  # fmt: skip
    rows = _rows(table)
    rows = rows[rows["label"].astype(str).str.len() > 0].reset_index(drop=True)
    global FOLDS
    folds, FOLDS = FOLDS, 5
    try:
        four = {"vibration_bands": False}
        phys = cross_val(lambda: PhysicsHypothesisClassifier(husky, **four), rows, kappa=3.0)
        plain, names = _renamed(rows, PHYS4)
        flat = cross_val(
            lambda: PhysicsHypothesisClassifier(husky, features=names, **four), plain, kappa=3.0
        )
    finally:
        FOLDS = folds
    print("  ablation, uncalibrated, per window / filtered:")
    _line("physics: 4 channels, forward models", phys)
    _line("same 4 columns, no physics", flat)
    out["ablation"] = {"physics": phys, "plain": flat}
    return out


def main() -> int:
    import os
    import warnings

    warnings.filterwarnings("ignore")
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    from tracksense.config import load_vehicle_config

    only = _sections(sys.argv[1:])
    vehicle = load_vehicle_config()
    t0 = time.perf_counter()
    tables = {name: _rows(campaign_table(name)) for name in CAMPAIGNS}
    sizes = ", ".join(
        f"{n} {t['recording'].nunique()} runs / {len(t)} windows" for n, t in tables.items()
    )
    print(f"simulated campaigns (cached in {CACHE}): {sizes}; {time.perf_counter() - t0:.0f} s")
    print("accuracy per window, and 'filtered': decided by the model's own temporal filter")
    print("(physics: its hypothesis recursion; GBM/BN: the HMM), p_stay 0.97, kappa 2")
    if "ablation" in only:
        ablations(tables["mixed"], vehicle)
    if "shift" in only:
        operating_point_shift(tables["slow_light"], tables["fast_heavy"], vehicle)
    if "zero" in only:
        zero_shot(tables["mixed"], vehicle)
    if "recovery" in only:
        truth = campaign_truth("fast_heavy")
        parameter_recovery(tables["mixed"], tables["fast_heavy"], truth, vehicle)
    if "real" in only:
        borealtc()
    print(f"\ntotal {time.perf_counter() - t0:.0f} s")
    args = " ".join(sys.argv[1:])
    print(
        f"reproduce: make bench-physics   (or .venv/bin/python benchmarks/bench_physics.py {args})"
    )
    return 0


SECTIONS = ("ablation", "shift", "zero", "recovery", "real")
USAGE = (
    "usage: bench_physics.py [--only SECTION[,SECTION...]] [--no-real]\n"
    f"  sections: {', '.join(SECTIONS)} (default: all; --no-real drops BorealTC)"
)


def _sections(argv: list[str]) -> set[str]:
    """The sections to run, from ``--only a,b`` and ``--no-real``; usage on a bad one."""
    if "-h" in argv or "--help" in argv:
        print(USAGE)
        raise SystemExit(0)
    chosen = set(SECTIONS)
    args = iter(argv)
    for a in args:
        if a == "--only" or a.startswith("--only="):
            value = a.split("=", 1)[1] if "=" in a else next(args, "")
            chosen = {v.strip() for v in value.split(",") if v.strip()}
        elif a != "--no-real":
            print(f"bench_physics.py: unknown argument {a!r}\n{USAGE}", file=sys.stderr)
            raise SystemExit(2)
    if chosen - set(SECTIONS) or not chosen:
        print(f"bench_physics.py: unknown section in {sorted(chosen)}\n{USAGE}", file=sys.stderr)
        raise SystemExit(2)
    if "--no-real" in argv:
        chosen.discard("real")
    return chosen


if __name__ == "__main__":
    sys.exit(main())
