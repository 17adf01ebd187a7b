"""One window's decision in-process: gate + classifier + temporal filter, thread CPU time.

Less load-sensitive than ``bench_live.py`` (no threads, no run queue in the figure: only
this thread's CPU time), so an old and a new tree can be compared on a shared machine. The
windows are the rows of recordings (``tracksense extract``), in each run's time order,
through the model file's runtime model, gate and HMM filter, as the live loop calls them:

- ``cold``: before each window, a 16 MB array is swept and the thread sleeps 3 ms (as live,
  where a window's features evict the caches, and a window comes every hop);
- ``warm``: back to back.

Reproduce, from the repo root (a model from ``bench_live.py`` or ``tracksense train``)::

    .venv/bin/tracksense extract RUN.mcap -o /tmp/run.parquet
    .venv/bin/python benchmarks/bench_decision.py MODEL.tsm /tmp/run.parquet

An old tree, side by side: ``git archive <commit> | tar -x -C /tmp/old`` and run its copy of
this file with the old package first on ``PYTHONPATH``; the probabilities it prints a digest
of must agree to round-off.
"""

from __future__ import annotations

import argparse
import gc
import math
import time

import numpy as np


def _parts(model_path: str):
    """(gate verdict, class probabilities, filter step) of one window, as the live loop runs
    them (the one-row paths where the tree has them)."""
    from tracksense.classifiers.persistence import ModelFile
    from tracksense.classifiers.temporal import make_filter

    mf = ModelFile.open(model_path)
    rt, gate = mf.live_model(), mf.runtime_gate()
    filt = make_filter(rt, p_stay=0.9, kappa=2.0)
    if hasattr(gate, "row_is_unknown"):
        unknown = gate.row_is_unknown
    else:

        def unknown(x):
            return bool(gate.is_unknown(x)[0])

    if hasattr(rt, "log_proba_row"):

        def proba(x):
            return [math.exp(v) for v in rt.log_proba_row(x)]
    else:

        def proba(x):
            return np.exp(rt.predict_log_proba(x)[0])

    return rt, gate, filt, unknown, proba


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("model")
    ap.add_argument("tables", nargs="+", help="feature tables (parquet) of recordings")
    args = ap.parse_args()
    import pandas as pd

    rt, gate, filt, unknown, proba = _parts(args.model)
    tab = pd.concat([pd.read_parquet(p) for p in args.tables], ignore_index=True)
    tab = tab[tab["valid"]] if "valid" in tab else tab
    names = rt.feature_names()
    X = np.column_stack(
        [tab[c].to_numpy(float) if c in tab else np.full(len(tab), np.nan) for c in names]
    )
    Xg = np.column_stack(
        [
            tab[c].to_numpy(float) if c in tab else np.full(len(tab), np.nan)
            for c in gate.feature_names
        ]
    )
    sweep = np.ones(2_000_000)
    for i in range(min(5, len(X))):  # first calls (imports, the rows' NaN patterns)
        unknown(Xg[i])
        proba(X[i])
    print(f"{len(X)} windows of {len(args.tables)} table(s), {len(names)} features")
    digest = 0.0
    for mode in ("cold", "warm"):
        filt.reset()
        res: dict[str, list[float]] = {"gate": [], "classifier": [], "filter": [], "total": []}
        gc.disable()
        for i in range(len(X)):
            if mode == "cold":
                sweep.sum()
                sweep[::7] += 1.0
                time.sleep(0.003)
            t0 = time.thread_time_ns()
            unk = unknown(Xg[i])
            t1 = time.thread_time_ns()
            p = proba(X[i])
            t2 = time.thread_time_ns()
            post = filt.update(p, not unk)
            t3 = time.thread_time_ns()
            for k, v in zip(res, (t1 - t0, t2 - t1, t3 - t2, t3 - t0), strict=True):
                res[k].append(v / 1e3)
            digest += float(np.dot(post, np.arange(1, len(post) + 1)))
        gc.enable()
        for k, v in res.items():
            a = np.array(v)
            print(
                f"  {mode} {k:<10} CPU us p50 {np.percentile(a, 50):7.1f}  p90 "
                f"{np.percentile(a, 90):7.1f}  p99 {np.percentile(a, 99):7.1f}"
            )
    print(f"digest of the filtered posteriors: {digest:.12f}")
    print(
        "reproduce: .venv/bin/python benchmarks/bench_decision.py "
        + " ".join([args.model, *args.tables])
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
