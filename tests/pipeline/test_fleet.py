"""Extraction on a dask fleet: each job's warning lines (``--config`` of another vehicle,
the streams' measured rates) reach the client, which is another process than the workers
(as on a real fleet), once each. A real dask.distributed LocalCluster (threads in this
process) serves the jobs of a client run as a subprocess; the client's stderr is what its
user sees."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

pytest.importorskip("dask.distributed")

REPO = Path(__file__).resolve().parents[2]
SAMPLE = REPO / "recordings" / "sand.mcap"  # recorded with the maXXII vehicle
MISMATCH = "recorded with vehicle 'maXXII'"

CLIENT = textwrap.dedent(
    """
    import sys
    from tracksense.pipeline.extract import extract_job

    address, path, forward = sys.argv[1], sys.argv[2], sys.argv[3] == "1"
    job = (path, "husky", None, None, "sand")
    if forward:
        from tracksense.pipeline.fleet import run_on_dask

        results = list(run_on_dask(extract_job, [job], workers=1, scheduler=address))
    else:  # the jobs mapped as they are without forwarding
        from dask.distributed import Client

        with Client(address, timeout="10s") as client:
            results = [client.submit(extract_job, job, pure=False).result()]
    (name, cols, error), = results
    print(f"rows={len(cols)} error={error!r}")
    """
)


@pytest.fixture(scope="module")
def scheduler():
    from dask.distributed import LocalCluster

    with LocalCluster(  # tcp: reachable from the client process (inproc is not)
        n_workers=1,
        threads_per_worker=1,
        processes=False,
        protocol="tcp",
        host="127.0.0.1",
        dashboard_address=None,
    ) as cluster:
        yield cluster.scheduler_address


def _client(address: str, forward: bool) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    argv = [sys.executable, "-c", CLIENT, address, str(SAMPLE), "1" if forward else "0"]
    return subprocess.run(argv, capture_output=True, text=True, timeout=300, env=env, cwd=REPO)


@pytest.mark.skipif(not SAMPLE.exists(), reason="recordings/sand.mcap absent")
def test_warnings_of_a_job_on_a_worker_reach_the_client_once(scheduler) -> None:
    plain = _client(scheduler, forward=False)
    assert plain.returncode == 0, plain.stderr
    assert "rows=" in plain.stdout and "error=''" in plain.stdout
    assert MISMATCH not in plain.stderr  # said on the worker only: lost to the user

    got = _client(scheduler, forward=True)
    assert got.returncode == 0, got.stderr
    assert got.stdout == plain.stdout  # the same result
    lines = [ln for ln in got.stderr.splitlines() if MISMATCH in ln]
    assert len(lines) == 1 and "'Husky A200'" in lines[0] and str(SAMPLE) in lines[0]
    # the other per-recording lines (the measured stream rates) come along too
    assert sum("stream measured at" in ln for ln in got.stderr.splitlines()) == 2


def test_captured_warnings_keep_this_threads_lines_only() -> None:
    import logging
    import threading

    from tracksense.pipeline.fleet import captured_warnings

    log = logging.getLogger("tracksense.test_fleet")
    other: list[str] = []

    def elsewhere() -> None:
        with captured_warnings() as lines:
            log.warning("from the other thread")
        other.extend(lines)

    with captured_warnings() as mine:
        log.warning("from this thread")
        t = threading.Thread(target=elsewhere)
        t.start()
        t.join()
    assert mine == ["from this thread"] and other == ["from the other thread"]
    assert not any(
        isinstance(h, logging.Handler) and h.__class__.__name__ == "_Catcher"
        for h in logging.getLogger("tracksense").handlers
    )  # removed when done


@pytest.mark.skipif(not SAMPLE.exists(), reason="recordings/sand.mcap absent")
def test_cli_extract_on_a_remote_scheduler_says_the_vehicle_mismatch_once(
    scheduler, tmp_path
) -> None:
    """`extract --engine dask --scheduler ADDR`: the job's mismatch line reaches the user."""
    out = tmp_path / "f.parquet"
    argv = [sys.executable, "-m", "tracksense.pipeline.cli", "extract", str(SAMPLE)]
    argv += ["--config", "husky", "--engine", "dask", "--scheduler", scheduler]
    argv += ["-o", str(out), "--quiet"]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    got = subprocess.run(argv, capture_output=True, text=True, timeout=300, env=env, cwd=REPO)
    assert got.returncode == 0, got.stderr
    assert out.stat().st_size > 0
    assert sum(MISMATCH in ln for ln in got.stderr.splitlines()) == 1, got.stderr


# An interrupted run on its own LocalCluster (worker processes): a job still running when
# the consumer stops (Ctrl-C there, raised here where it is deterministic), so the cluster
# cancels it and kills its worker as a Ctrl-C does.
INTERRUPTED = textwrap.dedent(
    """
    import sys, time
    from contextlib import closing
    from tracksense.pipeline.fleet import run_on_dask

    try:
        with closing(run_on_dask(time.sleep, [0, 60], workers=1, scheduler=None)) as items:
            for _ in items:
                raise KeyboardInterrupt
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
    """
)


def test_an_interrupted_local_cluster_prints_none_of_dasks_lines() -> None:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    argv = [sys.executable, "-c", INTERRUPTED]
    got = subprocess.run(argv, capture_output=True, text=True, timeout=300, env=env, cwd=REPO)
    assert got.returncode == 0, got.stderr
    # the worker's "Async instruction ... CancelledError", the nanny's "killing": none
    assert got.stderr.splitlines() == ["interrupted"], got.stderr


def test_the_progress_bar_is_closed_before_an_interrupt_leaves(monkeypatch, tmp_path) -> None:
    # a bar left open is redrawn when collected, after the CLI's "interrupted" line
    import tracksense.pipeline.extract as extract

    events: list[str] = []

    class Bar:
        def update(self) -> None:
            events.append("update")

        def close(self) -> None:
            events.append("close")

    def interrupted(_job):
        raise KeyboardInterrupt

    monkeypatch.setattr(extract, "_progress", lambda total, shown: Bar())
    monkeypatch.setattr(extract, "extract_job", interrupted)
    rec = tmp_path / "a.mcap"
    rec.write_bytes(b"\x89MCAP0\r\n")
    with pytest.raises(KeyboardInterrupt):
        extract.extract_files([rec])
    assert events == ["close"]


def _bad_file_job(_job: int) -> int:
    from tracksense.errors import TracksenseError

    raise TracksenseError("a bad file")


def test_a_job_error_leaves_dasks_loggers_as_they_were(scheduler) -> None:
    """Only an interrupt silences distributed's loggers: a job's error (a bad file) in a
    library or test process that extracts again must not hide dask's later warnings."""
    import logging

    from tracksense.errors import TracksenseError
    from tracksense.pipeline.fleet import run_on_dask

    logger = logging.getLogger("distributed")
    before = logger.level
    try:
        with pytest.raises(TracksenseError, match="a bad file"):
            list(run_on_dask(_bad_file_job, [1], workers=1, scheduler=scheduler))
        assert logger.level == before
    finally:
        logger.setLevel(before)
