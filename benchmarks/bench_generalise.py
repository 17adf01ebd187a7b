"""Decisions on data the model has not seen: scarce classes, unseen terrains, a small campaign.

Three stress families, each printed as one table (per-window accuracy, the live loop's
filtered decision, the ECE of both, the `unknown` rates):

1. **Scarce classes** (BorealTC, ../shared/datasets/borealtc): each class in turn keeps only
   its first 1, 2 and 3 runs (sorted by name), every other class all of its runs; GBM,
   5-fold grouped by run, ``--temporal hmm``. Plus the case of issue 12: one asphalt run
   and the first 4 runs of every other class.
2. **Open set**, leave one terrain out (BorealTC and a simulated campaign of 4 runs x 120 s
   per terrain): 5 folds grouped by run; the gate and the GBM are fitted on the training
   runs without that terrain; printed: the share of the left-out terrain's windows the gate
   calls unknown, and of the trained terrains' held-out windows. Then the same on the
   vehicle: a GBM trained on the campaign without mud, ``sand:45,mud:60,gravel:45`` replayed
   over 6 seeds (replay equals live).
3. **Small campaign, live schedule**: a Bayesian network trained on the 4 x 120 s campaign
   (as ``tracksense train`` stores it, with its gate), ``asphalt:40,sand:40,gravel:40,mud:40``
   replayed over 6 seeds: decisions right after 15 s into each segment, unknown share.
4. **What the gate measures**: on the schedules of 2 and 3, the unknown rates of the
   feature distance (the stored gate), the classifier's entropy, either and both, each
   threshold at the 99 % quantile of held-out-run scores of the training runs.

Reproduce: make bench-generalise   (or .venv/bin/python benchmarks/bench_generalise.py;
``--only scarce|open|small|measure`` for one family)
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
DATA = HERE.parent.parent / "shared" / "datasets" / "borealtc"
SMALL_SCHEDULE = "asphalt:40,sand:40,gravel:40,mud:40"
OPEN_SCHEDULE = "sand:45,mud:60,gravel:45"
SEEDS = range(31, 37)
SETTLE_S = 15.0  # decisions counted from this long after a change


def _row(name: str, m: dict[str, Any]) -> str:
    pw = m["per_window"]
    gap = m["accuracy"] - pw["accuracy"]
    line = (
        f"  {name:<22}{pw['accuracy']:>8.3f}{m['accuracy']:>10.3f}{gap:>+8.3f}"
        f"{pw['ece']:>9.3f}{m['ece']:>9.3f}{m['unknown']['fraction']:>9.3f}"
    )
    seen = m.get("without_single_run_classes")
    if seen:  # the class of one run is tested only by models that never saw it
        line += (
            f"   without {', '.join(seen['classes_left_out'])}: window "
            f"{seen['per_window']['accuracy']:.3f} / ECE {seen['per_window']['ece']:.3f}, "
            f"decision {seen['accuracy']:.3f} / ECE {seen['ece']:.3f}"
        )
    return line


HEADER = (
    f"  {'case':<22}{'window':>8}{'decision':>10}{'gap':>8}{'ECE win':>9}{'ECE dec':>9}"
    f"{'unknown':>9}"
)


def _borealtc_table(work: Path) -> Any:
    from tracksense.pipeline.extract import extract_files
    from tracksense.pipeline.import_csv import import_csv

    import_csv(DATA, layout="borealtc", vehicle="husky", out_dir=work, progress=False)
    files = sorted(work.glob("*.mcap"))
    return extract_files(files, workers=2, progress=False).table


def _subset(table: Any, keep: dict[str, int], default: int | None = None) -> Any:
    """The first ``keep[c]`` runs (sorted) of class c, ``default`` (None: all) of others."""
    chosen = []
    for c in sorted(table["label"].unique()):
        runs = sorted(table.loc[table["label"] == c, "recording"].unique())
        n = keep.get(c, default)
        chosen += runs if n is None else runs[:n]
    return table[table["recording"].isin(chosen)].reset_index(drop=True)


def scarce(table: Any, vehicle: Any) -> None:
    from tracksense.pipeline.cross_validation import evaluate_table

    print("1. scarce classes, BorealTC, GBM, 5-fold grouped by run, +HMM")
    print(HEADER)
    cases = [("1 asphalt + 4 others", _subset(table, {"asphalt": 1}, default=4))]
    for c in sorted(table["label"].unique()):
        cases += [(f"{c.lower()} x{n}", _subset(table, {c: n})) for n in (1, 2, 3)]
    worst_gap, worst_ece = 0.0, 0.0
    for name, sub in cases:
        t0 = time.perf_counter()
        m = evaluate_table(sub, "gbm", cv="run", vehicle=vehicle, temporal="hmm")
        print(f"{_row(name, m)}   ({time.perf_counter() - t0:.0f} s)", flush=True)
        worst_gap = min(worst_gap, m["accuracy"] - m["per_window"]["accuracy"])
        worst_ece = max(worst_ece, m["ece"], m["per_window"]["ece"])
    print(f"  worst decision - window: {worst_gap:+.3f} (target >= -0.010); "
          f"worst ECE {worst_ece:.3f} (target <= 0.10)")  # fmt: skip


def _open_set_rates(table: Any) -> list[tuple[str, float, float]]:
    """(left-out class, its unknown share, trained classes' held-out unknown share)."""
    from sklearn.model_selection import StratifiedGroupKFold

    from tracksense.classifiers.gate import DistanceGate

    y = table["label"].to_numpy()
    groups = table["recording"].to_numpy()
    out = []
    for novel in sorted(np.unique(y)):
        hit_novel, n_novel, hit_known, n_known = 0, 0, 0, 0
        split = StratifiedGroupKFold(5, shuffle=True, random_state=0)
        for train, test in split.split(np.zeros(len(y)), y, groups):
            train = train[y[train] != novel]
            gate = DistanceGate().fit(table.iloc[train])
            unknown = gate.is_unknown(table.iloc[test])
            is_novel = y[test] == novel
            hit_novel += int(unknown[is_novel].sum())
            n_novel += int(is_novel.sum())
            hit_known += int(unknown[~is_novel].sum())
            n_known += int((~is_novel).sum())
        out.append((str(novel), hit_novel / max(n_novel, 1), hit_known / max(n_known, 1)))
    return out


def open_set(name: str, table: Any) -> None:
    print(f"2. open set, {name}: leave one terrain out (5-fold grouped by run)")
    print(f"  {'left out':<14}{'its windows unknown':>20}{'trained unknown':>17}")
    for novel, r_novel, r_known in _open_set_rates(table):
        print(f"  {novel.lower():<14}{r_novel:>20.3f}{r_known:>17.3f}", flush=True)
    print("  targets: left-out terrain >= 0.80 unknown, trained <= 0.05")


def _train_file(table: Any, classifier: str, out: Path, vehicle: Any) -> Path:
    from tracksense.classifiers.gate import DistanceGate
    from tracksense.classifiers.persistence import save_model
    from tracksense.pipeline.train import make_classifier

    model = make_classifier(classifier, vehicle=vehicle).fit(table, table["label"].to_numpy())
    return save_model(model, out, training_table=table, gate=DistanceGate().fit(table))


def _schedule_recordings(vehicle: Any, schedule: str, work: Path) -> list[Path]:
    """The schedule simulated once per seed."""
    from tracksense.pipeline.live import parse_schedule
    from tracksense.pipeline.simulate.run import simulate_recording

    plan = parse_schedule(schedule)
    total = sum(s for _, s in plan)
    out = []
    for seed in SEEDS:
        path = work / f"{schedule.replace(':', '').replace(',', '-')}-s{seed}.mcap"
        if not path.exists():
            simulate_recording(vehicle, plan, total, path, seed=seed)
        out.append(path)
    return out


def _schedule_runs(model_path: Path, vehicle: Any, schedule: str, work: Path) -> list[Any]:
    """Decisions of the schedule replayed over each seed (the live loop, offline)."""
    from tracksense.pipeline.live import load_model_file
    from tracksense.pipeline.replay import replay_recording

    model, options = load_model_file(model_path)
    runs = []
    for rec in _schedule_recordings(vehicle, schedule, work):
        ds = replay_recording(rec, model, config=vehicle, **options)
        runs.append([d for d in ds if np.isfinite(d.t_end)])
    return runs


def _truth(plan: list[tuple[str, float]], t_start: float, t_end: float) -> tuple[str | None, float]:
    """Terrain under a whole window (None: it spans a change) and the time since the change."""
    start = 0.0
    for terrain, seconds in plan:
        if start <= t_start and t_end <= start + seconds + 1e-9:
            return terrain, t_end - start
        start += seconds
    return None, 0.0


def _schedule_figures(runs: list[Any], schedule: str, novel: str | None = None) -> None:
    from tracksense.pipeline.live import parse_schedule

    plan = parse_schedule(schedule)
    settled = right = settled_unknown = known = known_unknown = novel_n = novel_unknown = 0
    per: dict[str, list[int]] = {}  # terrain -> [right, settled]
    edges = np.cumsum([0.0] + [sec for _, sec in plan])
    ood_at_edge = 0  # out-of-distribution windows that start or end at a change or the end
    for ds in runs:
        for d in ds:
            terrain, since = _truth(plan, d.t_start, d.t_end)
            if terrain is None:
                continue
            if terrain == novel:
                novel_n += 1
                novel_unknown += d.label == "unknown"
                continue
            known += 1
            known_unknown += d.reason == "out_of_distribution"
            at_edge = np.isclose(edges, d.t_start).any() or np.isclose(edges, d.t_end).any()
            ood_at_edge += d.reason == "out_of_distribution" and bool(at_edge)
            if since >= SETTLE_S:
                settled += 1
                right += d.label == terrain
                settled_unknown += d.label == "unknown"
                per.setdefault(terrain, [0, 0])[0] += d.label == terrain
                per[terrain][1] += 1
    share = right / max(settled, 1)
    ood = known_unknown / max(known, 1)
    print(f"  trained terrains: {right}/{settled} = {share:.3f} decisions right {SETTLE_S:g} s "
          f"after a change (target >= 0.95); out_of_distribution {known_unknown}/{known} = "
          f"{ood:.3f} (target <= 0.05)")  # fmt: skip
    print(f"    {ood_at_edge} of the {known_unknown} out_of_distribution windows start or end "
          "at a terrain change or at the recording's end")  # fmt: skip
    print(f"    of the {settled - right} wrong settled decisions: {settled_unknown} unknown, "
          f"{settled - right - settled_unknown} another terrain; right per terrain "
          + ", ".join(f"{t} {r}/{n}" for t, (r, n) in sorted(per.items())))  # fmt: skip
    if novel is not None:
        rate = novel_unknown / max(novel_n, 1)
        print(f"  never-trained {novel}: {novel_unknown}/{novel_n} = {rate:.3f} windows "
              "unknown (target >= 0.80)")  # fmt: skip


def _entropy(model: Any, table: Any) -> np.ndarray:
    p = np.clip(model.predict_proba(table), 1e-12, 1.0)
    return -(p * np.log(p)).sum(axis=1)


def _measure_case(train: Any, test: Any, classifier: str, vehicle: Any) -> dict[str, Any]:
    """Unknown masks of the schedule windows for each gate measure, every threshold at the
    99 % quantile of held-out-run scores of the training runs (5 grouped folds)."""
    from sklearn.model_selection import GroupKFold

    from tracksense.classifiers.gate import DistanceGate
    from tracksense.pipeline.train import make_classifier

    y, groups = train["label"].to_numpy(), train["recording"].to_numpy()
    held = []
    for tr, te in GroupKFold(5).split(train, y, groups):
        part = make_classifier(classifier, vehicle=vehicle).fit(train.iloc[tr], y[tr])
        held.append(_entropy(part, train.iloc[te]))
    model = make_classifier(classifier, vehicle=vehicle).fit(train, y)
    by_distance = DistanceGate().fit(train).is_unknown(test)
    by_entropy = _entropy(model, test) > np.quantile(np.concatenate(held), 0.99)
    return {
        "distance": by_distance,
        "entropy": by_entropy,
        "either": by_distance | by_entropy,
        "both": by_distance & by_entropy,
    }


def gate_measures(camp: Any, vehicle: Any, work: Path) -> None:
    """What the gate measures: feature distance, classifier entropy, either, both; on the
    small campaign's schedule and on the schedule with a never-trained terrain."""
    from tracksense.pipeline.extract import extract_files

    def windows(schedule: str) -> Any:
        paths = _schedule_recordings(vehicle, schedule, work)
        t = extract_files(paths, workers=2, progress=False).table
        return t[t["valid"] & ~t["label_mixed"]].reset_index(drop=True)

    print("4. what the gate measures (schedule windows extracted offline, 6 seeds; thresholds "
          "at the 99 % quantile of held-out runs):")  # fmt: skip
    print(f"  {'case':<26}{'measure':<10}{'trained unknown':>16}{'novel unknown':>15}")
    no_mud = camp[camp["label"] != "mud"].reset_index(drop=True)
    cases = [
        ("small campaign (3.), BN", camp, SMALL_SCHEDULE, "bayesnet"),
        ("without mud (2.), GBM", no_mud, OPEN_SCHEDULE, "gbm"),
        ("without mud (2.), BN", no_mud, OPEN_SCHEDULE, "bayesnet"),
    ]
    for name, train, schedule, classifier in cases:
        test = windows(schedule)
        novel = ~test["label"].isin(train["label"].unique()).to_numpy()
        for measure, unknown in _measure_case(train, test, classifier, vehicle).items():
            rate = f"{unknown[novel].mean():>15.3f}" if novel.any() else f"{'-':>15}"
            print(
                f"  {name[:33]:<34}{measure:<10}{unknown[~novel].mean():>16.3f}{rate}", flush=True
            )
    print("  targets: trained <= 0.05 unknown; never-trained terrain >= 0.80")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", choices=("scarce", "open", "small", "measure"), help="one family")
    args = ap.parse_args()
    warnings.filterwarnings("ignore")
    from tracksense.config import load_vehicle_config
    from tracksense.pipeline.extract import extract_files
    from tracksense.pipeline.simulate.run import simulate_campaign

    t0 = time.perf_counter()
    work = Path(tempfile.mkdtemp(prefix="tracksense-generalise-"))
    boreal = None
    if args.only in (None, "scarce", "open"):
        if DATA.is_dir():
            boreal = _borealtc_table(work / "borealtc")
        else:
            print(f"BorealTC cases skipped: {DATA} not present")
    tracked = load_vehicle_config()
    if boreal is not None and args.only in (None, "scarce"):
        scarce(boreal, load_vehicle_config("husky"))
    camp = None
    if args.only in (None, "open", "small", "measure"):
        runs = simulate_campaign(
            work / "camp", runs_per_terrain=4, duration_s=120.0, seed=1, workers=2,
            progress=False,
        )  # fmt: skip
        camp = extract_files([r.path for r in runs], workers=2, progress=False).table
        camp = camp[camp["valid"]].reset_index(drop=True)
    if args.only in (None, "open"):
        if boreal is not None:
            open_set("BorealTC", boreal[boreal["valid"]].reset_index(drop=True))
        open_set("simulated campaign 4 x 120 s", camp)
        path = _train_file(camp[camp["label"] != "mud"], "gbm", work / "no-mud.tsm", tracked)
        print(f"  live schedule {OPEN_SCHEDULE}, GBM trained without mud, {len(SEEDS)} seeds:")
        _schedule_figures(_schedule_runs(path, tracked, OPEN_SCHEDULE, work), OPEN_SCHEDULE, "mud")
    if args.only in (None, "small"):
        print(f"3. small campaign (4 x 120 s per terrain), bayesnet, live schedule "
              f"{SMALL_SCHEDULE}, {len(SEEDS)} seeds:")  # fmt: skip
        path = _train_file(camp, "bayesnet", work / "bn.tsm", tracked)
        _schedule_figures(_schedule_runs(path, tracked, SMALL_SCHEDULE, work), SMALL_SCHEDULE)
    if args.only in (None, "measure"):
        gate_measures(camp, tracked, work)
    print(f"total {time.perf_counter() - t0:.0f} s")
    print("reproduce: make bench-generalise")
    return 0


if __name__ == "__main__":
    sys.exit(main())
