"""``make demo``: the main job on the simulated vehicle, end to end.

simulate a labelled campaign -> extract features -> cross-validate the classifiers (grouped
by run) -> confusion-matrix reports -> train a model for ``tracksense live``.

    python -m tracksense.pipeline.demo --out-dir demo-out
    python -m tracksense.pipeline.demo --make-recordings recordings   # the sample files
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from tracksense.errors import TracksenseError

SAMPLE_SECONDS = 15.0


def make_recordings(out_dir: Path) -> list[Path]:
    """The small sample recordings shipped in recordings/ (one per terrain)."""
    from tracksense.config import load_vehicle_config
    from tracksense.pipeline.simulate.run import simulate_recording
    from tracksense.pipeline.simulate.terrain import TERRAIN_NAMES

    out_dir.mkdir(parents=True, exist_ok=True)
    config = load_vehicle_config()
    return [
        simulate_recording(config, t, SAMPLE_SECONDS, out_dir / f"{t}.mcap", seed=i + 1)
        for i, t in enumerate(TERRAIN_NAMES)
    ]


def run_demo(out_dir: Path, *, runs_per_terrain: int, duration_s: float, workers: int) -> Path:
    from tracksense.pipeline.console import WarningsOnce
    from tracksense.pipeline.cross_validation import evaluate_table
    from tracksense.pipeline.extract import extract_files, write_table
    from tracksense.pipeline.report import write_report
    from tracksense.pipeline.simulate.run import simulate_campaign
    from tracksense.pipeline.train import CLASSIFIERS

    t0 = time.perf_counter()
    print(f"1/4 simulating {4 * runs_per_terrain} runs of {duration_s:g} s (seed 1) ...")
    runs = simulate_campaign(
        out_dir / "campaign",
        runs_per_terrain=runs_per_terrain,
        duration_s=duration_s,
        workers=workers,
    )
    print("2/4 extracting features ...")
    result = extract_files([r.path for r in runs], workers=workers)
    if result.errors:
        raise TracksenseError(f"extraction failed: {result.errors[0]}")
    table_path = write_table(result.table, out_dir / "features.parquet")
    valid = int(result.table["valid"].sum())
    print(f"    {len(result.table)} windows ({valid} valid) -> {table_path}")

    print("3/4 cross-validating, 5 folds grouped by run ...")
    pages = {}
    lines = []
    for name in CLASSIFIERS:
        with WarningsOnce(f"demo ({name})"):  # each kind once with its count, as evaluate does
            metrics = evaluate_table(result.table, name, cv="run", folds=5)
        pages[name] = write_report(metrics, out_dir / f"report-{name}")
        recall = {c: v["recall"] for c, v in metrics["per_class"].items()}
        per_class = "  ".join(f"{c} {r:.2f}" for c, r in sorted(recall.items()))
        lines.append(
            f"    {name:<9} accuracy {metrics['accuracy']:.3f}  macro-F1 "
            f"{metrics['macro_f1']:.3f}  ECE {metrics['ece']:.3f}   recall: {per_class}"
        )
        print(lines[-1])

    print("4/4 training the live model ...")
    from tracksense.classifiers.persistence import save_model
    from tracksense.pipeline.train import make_classifier, training_rows

    rows = training_rows(result.table)
    from tracksense.classifiers.gate import DistanceGate

    model = make_classifier("bayesnet").fit(rows, rows["label"].to_numpy())
    gate = DistanceGate().fit(rows)  # as 'tracksense train' stores it
    model_path = save_model(model, out_dir / "model-bayesnet.tsm", training_table=rows, gate=gate)
    print(f"    {model_path}")
    print(f"done in {time.perf_counter() - t0:.0f} s")
    for name, page in pages.items():
        print(f"report ({name}): {page}")
    exe = Path(sys.executable).parent / "tracksense"
    cli = str(exe) if exe.exists() else "tracksense"
    print(f"try: {cli} live --sim asphalt:40,gravel:40,mud:40,sand:40 --model {model_path}")
    return pages["bayesnet"]


def build_parser() -> argparse.ArgumentParser:
    """The demo's command line (``make demo`` runs it with the defaults)."""
    ap = argparse.ArgumentParser(prog="python -m tracksense.pipeline.demo", description=__doc__)
    ap.add_argument("--out-dir", default="demo-out", help="output folder (default: demo-out)")
    ap.add_argument(
        "--runs-per-terrain", type=int, default=10, help="simulated runs per terrain (default: 10)"
    )
    ap.add_argument("--duration", type=float, default=120.0, help="seconds per run (default: 120)")
    ap.add_argument("--workers", type=int, default=2, help="processes (default: 2)")
    ap.add_argument("--make-recordings", metavar="DIR", help="only write the sample recordings")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        if args.make_recordings:
            for path in make_recordings(Path(args.make_recordings)):
                print(path)
            return 0
        run_demo(
            Path(args.out_dir),
            runs_per_terrain=args.runs_per_terrain,
            duration_s=args.duration,
            workers=args.workers,
        )
    except TracksenseError as err:
        print(f"demo: error: {err}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
