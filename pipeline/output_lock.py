"""One session at a time on an output file: ``live -o`` and ``record -o`` lock it.

A session holds an exclusive ``flock`` on its hidden partial ``.NAME.partial`` (the file
``live`` writes until it has started, then renames to NAME: the lock goes with the file)
for as long as it runs. A second session given the same ``-o`` finds the partial, or the
output itself, locked and is refused before any work. The kernel drops the lock when the
process dies, so a session that was killed blocks nothing.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import sys
from pathlib import Path

from tracksense.errors import UsageError

__all__ = ["OutputLock", "lock_output", "output_busy", "partial_path"]

_ATTEMPTS = 3  # a partial unlinked between our open and our lock: open it again
# flock refused by the file system itself (NFSv3 without lockd, some FUSE/CIFS/9p mounts)
NO_LOCK_ERRNOS = frozenset({errno.ENOLCK, errno.EOPNOTSUPP, errno.ENOSYS, errno.EINVAL})


def partial_path(output: Path) -> Path:
    """Where ``live -o OUTPUT`` writes until its session has started: a hidden sibling (the
    same file system, so the rename is atomic), so that a start that fails (a bus that is
    down, a port in use) leaves an existing OUTPUT as it was."""
    return output.with_name(f".{output.name}.partial")


def output_busy(path: Path) -> bool:
    """Whether another process holds the lock of the regular file at ``path``."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_NOFOLLOW)
    except OSError:
        return False  # none there (or no regular file): nobody writes it
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    except OSError as err:
        if err.errno in NO_LOCK_ERRNOS:
            return False  # cannot tell on this file system: the lock warns once
        raise
    finally:
        os.close(fd)
    return False


class OutputLock:
    """The lock of one session on ``target`` (links resolved), held until :meth:`release`.

    Raises
    ------
    UsageError
        Another session holds the partial or ``target`` (exit 2, before the work).
    """

    def __init__(self, target: Path) -> None:
        self.target = target
        self.partial = partial_path(target)
        self._fd: int | None = None
        self.created = False  # whether this session made the partial (else a dead one's)
        self.unlocked = False  # the file system refused flock: running without the lock
        for _ in range(_ATTEMPTS):
            if self._try_partial():
                break
        else:
            raise self._refusal(self.partial)
        if output_busy(target):  # a session that started before us writes the output itself
            self.release(remove=self.created)
            raise self._refusal(target)

    def _refusal(self, held: Path) -> UsageError:
        return UsageError(
            f"-o {self.target}: another live or record session is writing it (it holds "
            f"{held}); wait for it to end, or choose another -o"
        )

    def _try_partial(self) -> bool:
        """Open and lock the partial; False when it went away before it was locked."""
        try:
            fd = os.open(self.partial, os.O_RDWR | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o644)
            created = True
        except FileExistsError:  # a running session's, or one a killed session left
            try:
                fd = os.open(self.partial, os.O_RDWR | os.O_NOFOLLOW)
            except FileNotFoundError:  # gone meanwhile: try again
                return False
            except OSError as err:  # a link or a folder put there
                raise UsageError(f"-o {self.target}: cannot use {self.partial}: "
                                 f"{err.strerror}") from err  # fmt: skip
            created = False
        except OSError as err:  # a folder that cannot be written
            raise UsageError(f"-o {self.target}: cannot write there: {err.strerror}") from err
        try:
            return self._lock(fd, created)
        except BaseException as err:
            os.close(fd)
            if created and not isinstance(err, UsageError):  # a refusal: the partial is theirs
                with contextlib.suppress(OSError):
                    self.partial.unlink()
            raise

    def _lock(self, fd: int, created: bool) -> bool:
        """Lock the open partial ``fd``; False when it is no longer the file at its name."""
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise self._refusal(self.partial) from None
        except OSError as err:
            if err.errno not in NO_LOCK_ERRNOS:
                raise
            if not self.unlocked:
                warn_unlocked(self.target, err)
            self.unlocked = True
        try:  # still the file at that name (not one its session unlinked meanwhile)
            same = os.path.samestat(os.fstat(fd), os.stat(self.partial))
        except FileNotFoundError:
            same = False
        if not same:
            os.close(fd)
            return False
        self._fd, self.created = fd, created
        return True

    def release(self, *, remove: bool = False) -> None:
        """Drop the lock; ``remove``: delete the partial first (a session that wrote
        nothing there, or whose file is discarded)."""
        if self._fd is None:
            return
        if remove:
            with contextlib.suppress(FileNotFoundError):
                if os.path.samestat(os.fstat(self._fd), os.stat(self.partial)):
                    self.partial.unlink()
        os.close(self._fd)
        self._fd = None


def warn_unlocked(target: Path, err: OSError) -> None:
    """The one line saying this session runs without the lock."""
    print(
        f"tracksense: warning: -o {target}: its file system cannot lock files "
        f"({err.strerror or os.strerror(err.errno or 0)}), so a second session writing it "
        "is not detected",
        file=sys.stderr,
    )


def lock_output(output: str | Path) -> OutputLock | None:
    """The lock of ``-o output`` (links resolved), or None for an output that is no regular
    file (``/dev/null``, a FIFO: nothing to protect, no partial beside it)."""
    target = Path(os.path.realpath(output))
    if target.exists() and not target.is_file():
        return None
    return OutputLock(target)
