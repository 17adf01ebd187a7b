"""Jobs on a dask.distributed cluster, each job's warning lines brought back to the client.

A job's warnings (``--config`` of another vehicle, a stream's measured rate, a damaged
chunk: ``logging`` warnings of the ``tracksense`` loggers) are printed where the job runs.
On a fleet that is a worker's log on another machine, so the user never sees them: here
each job's lines are caught on its worker thread (not printed there) and returned with its
result, and the client says them, the same lines a local run prints.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable, Generator, Iterator, Sequence
from contextlib import contextmanager, suppress
from typing import Generic, TypeVar

from tracksense.errors import TracksenseError

__all__ = [
    "WithWarnings",
    "captured_warnings",
    "quiet_distributed",
    "run_on_dask",
    "say_warnings",
]

A = TypeVar("A")
R = TypeVar("R")

QUIET_TIMEOUT_S = 5.0  # an interrupted run waits at most this for its workers' loggers
ROOT_LOGGER = "tracksense"  # every module logs under it (logging.getLogger(__name__))
log = logging.getLogger(__name__)


class _Catcher(logging.Handler):
    """On the ``tracksense`` logger while a job runs: a record of a capturing thread is
    kept (and not printed); any other is printed as Python would without this handler
    (its last-resort handler, when no other handler is on the logger's way up)."""

    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.lines: dict[int, list[str]] = {}  # thread id -> its job's lines

    def emit(self, record: logging.LogRecord) -> None:
        lines = self.lines.get(record.thread or 0)
        if lines is not None:
            lines.append(record.getMessage())
            return
        last = logging.lastResort
        if last is not None and not _other_handlers(record.name) and record.levelno >= last.level:
            last.handle(record)


def _other_handlers(name: str) -> bool:
    """A handler other than the catcher between the logger ``name`` and the root."""
    logger: logging.Logger | None = logging.getLogger(name)
    while logger is not None:
        if any(h is not _CATCHER for h in logger.handlers):
            return True
        if not logger.propagate:
            return False
        logger = logger.parent
    return False


_CATCHER = _Catcher()
_LOCK = threading.Lock()
_USERS = [0]  # jobs capturing now (the catcher is on the logger while any is)


@contextmanager
def captured_warnings() -> Iterator[list[str]]:
    """The warning lines the ``tracksense`` loggers give on this thread inside the block,
    kept in the list yielded instead of printed (other threads print theirs as before)."""
    lines: list[str] = []
    ident = threading.get_ident()
    with _LOCK:
        if _USERS[0] == 0:
            logging.getLogger(ROOT_LOGGER).addHandler(_CATCHER)
        _USERS[0] += 1
        _CATCHER.lines[ident] = lines
    try:
        yield lines
    finally:
        with _LOCK:
            _CATCHER.lines.pop(ident, None)
            _USERS[0] -= 1
            if _USERS[0] == 0:
                logging.getLogger(ROOT_LOGGER).removeHandler(_CATCHER)


class WithWarnings(Generic[A, R]):
    """``job`` (a module-level function, so that it pickles by name) returning
    ``(result, warning lines)``: what a worker sends back."""

    def __init__(self, job: Callable[[A], R]) -> None:
        self.job = job

    def __call__(self, args: A) -> tuple[R, list[str]]:
        with captured_warnings() as lines:
            result = self.job(args)
        return result, lines


def say_warnings(lines: Sequence[str]) -> None:
    """A job's warning lines, said on this side (as the job would have said them locally)."""
    for line in lines:
        log.warning(line)


def run_on_dask(
    job: Callable[[A], R],
    jobs: Sequence[A],
    *,
    workers: int,
    scheduler: str | None,
) -> Generator[R, None, None]:
    """The results of ``job`` over ``jobs`` on a dask.distributed cluster (a LocalCluster
    of ``workers`` processes when no ``scheduler`` address is given), in completion order;
    each job's warning lines are said on the client as its result comes in.

    Raises
    ------
    TracksenseError
        The scheduler cannot be reached.
    """
    from dask.distributed import Client, LocalCluster, as_completed

    cluster = None
    try:
        if scheduler:
            client = Client(scheduler, timeout="10s")
        else:
            cluster = LocalCluster(
                n_workers=workers,
                threads_per_worker=1,
                processes=True,
                dashboard_address=None,
                # the scheduler's HTTP routes listen even without a dashboard, by default on
                # 8787: a second extract at once would warn "Port 8787 is already in use"
                scheduler_kwargs={"dashboard": False, "dashboard_address": "127.0.0.1:0"},
                host="127.0.0.1",
            )
            client = Client(cluster)
    except OSError as err:
        raise TracksenseError(f"cannot reach dask scheduler {scheduler}: {err}") from err
    stopped = False
    try:
        futures = client.map(WithWarnings(job), list(jobs), pure=False)
        for future in as_completed(futures):
            result, lines = future.result()
            say_warnings(lines)
            yield result
    except (KeyboardInterrupt, GeneratorExit):  # Ctrl-C, or the caller stopped early:
        stopped = True  # jobs are cut short (a job's error is news: dask may say more)
        raise
    finally:
        if stopped:
            quiet_distributed()
            if cluster is not None:  # our own workers (a fleet's logs are its own)
                with suppress(Exception):  # a worker stuck in a call: not waited for
                    client.run(quiet_distributed, callback_timeout=QUIET_TIMEOUT_S)
        client.close()
        if cluster is not None:
            cluster.close()


def quiet_distributed() -> None:
    """distributed's loggers of this process to CRITICAL, for its remaining life: the
    cancelled jobs and killed workers of an interrupted run are dask's own lines ("Async
    instruction ... ended with CancelledError", "Worker process still alive ... killing"),
    not news to the user, who has the CLI's "interrupted"."""
    names = [n for n in logging.root.manager.loggerDict if n.split(".")[0] == "distributed"]
    for name in ["distributed", *names]:
        logging.getLogger(name).setLevel(logging.CRITICAL)
