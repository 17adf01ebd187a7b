"""Shared pieces of the benchmarks: run the classifiers and print one table; thread clocks;
one child process measured whole (wall, CPU, peak RSS) on one core; a git revision's tree
to import, for side-by-side runs."""

from __future__ import annotations

import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

CLASSIFIERS = ("gbm", "bayesnet", "physics")
PLAYER_THREAD = "virtual-vehicle"  # the simulated vehicle's player thread (SimRig)


def thread_cpu(threads: list[threading.Thread]) -> dict[str, float]:
    """CPU seconds so far of each live thread, by name (per-thread clocks)."""
    out = {}
    for t in threads:
        if t.ident is not None and t.is_alive():
            out[t.name] = time.clock_gettime(time.pthread_getcpuclockid(t.ident))
    return out


def evaluate_all(
    table: Any, *, vehicle: Any, protocols: tuple[str, ...] = ("window", "run")
) -> dict[tuple[str, str], dict[str, Any]]:
    """Metrics of every classifier under every protocol, with and without the HMM filter."""
    from tracksense.pipeline.cross_validation import evaluate_table

    out = {}
    for name in CLASSIFIERS:
        for cv in protocols:
            t0 = time.perf_counter()
            m = evaluate_table(table, name, cv=cv, folds=5, vehicle=vehicle, temporal="hmm")
            m["wall_s"] = time.perf_counter() - t0
            out[(name, cv)] = m
            print(f"  ... {name} {cv}: {m['wall_s']:.0f} s", flush=True)
    return out


def print_table(results: dict[tuple[str, str], dict[str, Any]]) -> None:
    print(
        f"{'classifier':<11}{'protocol':<9}{'acc/window':>11}{'acc+HMM':>9}{'macro-F1':>9}"
        f"{'ECE/window':>11}{'ECE+HMM':>8}{'unknown':>8}   per-class recall (+HMM)"
    )
    for (name, cv), m in results.items():
        pw = m["per_window"]
        recall = "  ".join(f"{c} {v['recall']:.2f}" for c, v in sorted(m["per_class"].items()))
        print(
            f"{name:<11}{cv:<9}{pw['accuracy']:>11.3f}{m['accuracy']:>9.3f}"
            f"{m['macro_f1']:>9.3f}{pw['ece']:>11.3f}{m['ece']:>8.3f}"
            f"{m['unknown']['fraction']:>8.3f}   {recall}"
        )
    hmm = {name: m["temporal"] for (name, _), m in results.items() if "temporal" in m}
    if hmm:
        p_stay = next(iter(hmm.values()))["p_stay"]
        kappa = ", ".join(f"{name} {t['kappa']:g}" for name, t in hmm.items())
        print(f"HMM: p_stay {p_stay:.3f} per hop; evidence tempering kappa: {kappa}")


def fold_seed_spread(
    table: Any, name: str, *, vehicle: Any, seeds: tuple[int, ...] = (1, 2, 3)
) -> None:
    """Run-grouped figures of one classifier under other random assignments of runs to folds:
    with tens of runs, which runs share a fold moves the figure by about a point."""
    from tracksense.pipeline.cross_validation import evaluate_table

    for seed in seeds:
        m = evaluate_table(
            table, name, cv="run", folds=5, seed=seed, vehicle=vehicle, temporal="hmm"
        )
        pw = m["per_window"]
        print(
            f"  {name} run-grouped, fold seed {seed}: acc/window {pw['accuracy']:.3f}, "
            f"+HMM {m['accuracy']:.3f}; ECE/window {pw['ece']:.3f}, +HMM {m['ece']:.3f}",
            flush=True,
        )


# A tiny parent for each measured command: Linux keeps a process's peak RSS across fork and
# exec, so a child forked from the (large) benchmark process would report its RSS.
WRAP = """
import os, sys, time
t0 = time.perf_counter()
pid = os.fork()
if pid == 0:
    os.execvp(sys.argv[1], sys.argv[1:])
_, status, usage = os.wait4(pid, 0)
cpu = usage.ru_utime + usage.ru_stime
print(time.perf_counter() - t0, cpu, usage.ru_maxrss, os.waitstatus_to_exitcode(status))
"""


def pinned(cmd: list[str]) -> list[str]:
    """``cmd`` pinned to core 0 (taskset), where taskset exists."""
    from shutil import which

    return ["taskset", "-c", "0", *cmd] if which("taskset") else cmd


def measure_process(cmd: list[str], *, site: bool = True) -> tuple[float, float, float, int, str]:
    """(wall s, CPU s = user + sys, peak RSS MiB, exit code, stderr) of ``cmd`` run whole on
    one core; ``site=False`` starts the wrapper without site imports."""
    py = [sys.executable] if site else [sys.executable, "-S"]
    done = subprocess.run(
        [*py, "-c", WRAP, *pinned(cmd)], capture_output=True, text=True, check=False
    )
    wall, cpu, rss_kib, code = done.stdout.split()[-4:]
    return float(wall), float(cpu), int(rss_kib) / 1024, int(code), done.stderr  # KiB on Linux


def tree_path(rev: str, folder: Path) -> Path:
    """A folder to put on PYTHONPATH that imports ``tracksense`` from git revision ``rev``
    (the package-dir layout: tracksense/ plus the stage folders at the repository root)."""
    import io
    import tarfile

    root = Path(__file__).resolve().parents[1]
    tree, shim = folder / "tree", folder / "shim" / "tracksense"
    tree.mkdir()
    archive = subprocess.run(["git", "-C", str(root), "archive", rev], capture_output=True)
    if archive.returncode != 0:
        raise SystemExit(f"git archive {rev}: {archive.stderr.decode().strip()}")
    with tarfile.open(fileobj=io.BytesIO(archive.stdout)) as tar:
        tar.extractall(tree, filter="data")
    shim.mkdir(parents=True)
    for entry in (tree / "tracksense").iterdir():
        (shim / entry.name).symlink_to(entry)
    for stage in ("drivers", "features", "classifiers", "pipeline"):
        if (tree / stage).is_dir():
            (shim / stage).symlink_to(tree / stage)
    return shim.parent
