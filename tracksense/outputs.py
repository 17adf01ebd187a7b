"""Output files written whole or not at all.

Every file tracksense writes (a model, a feature table, a report's figures and page) is
written under a temporary name beside its target and renamed into place once it is
complete: a full disk or a read-only folder leaves the earlier file (or none), never a
truncated one under the final name, and the temporary is removed. An ``OSError`` while
writing becomes :class:`OutputError`, one line naming the target and the system's reason.
"""

from __future__ import annotations

import errno
import os
import re
import shutil
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from pathlib import Path
from types import TracebackType

from tracksense.errors import TracksenseError

__all__ = ["WRITE_ERRNOS", "OutputError", "StagedFiles", "atomic_path", "os_reason"]

# errno values that say the environment (disk, mount, permissions) refused a write: never
# a bug of ours, so the CLI reports them in one line wherever they come from
WRITE_ERRNOS = frozenset(
    code
    for code in (
        errno.ENOSPC,
        getattr(errno, "EDQUOT", None),
        errno.EROFS,
        errno.EFBIG,
        errno.EACCES,
        errno.EPERM,
        errno.EIO,
    )
    if code is not None
)
# pyarrow raises a bare OSError whose text carries the errno: "... [errno 28] No space ..."
_TEXT_ERRNO = re.compile(r"\[errno (\d+)\]", re.IGNORECASE)


class OutputError(TracksenseError):
    """An output file or folder could not be written (full disk, read-only folder...)."""


def os_reason(err: OSError) -> str:
    """The system's reason of ``err`` ("No space left on device"), also for libraries that
    put the errno in the message only (pyarrow)."""
    if err.strerror:
        return str(err.strerror)
    found = _TEXT_ERRNO.search(str(err))
    if found:
        return os.strerror(int(found.group(1)))
    return str(err) or type(err).__name__


def _temporary(target: Path) -> Path:
    # hidden, unique to the process, and with the target's suffix: writers that choose
    # the format by suffix (matplotlib, pyarrow) write the same bytes
    return target.with_name(f".{target.stem}.{os.getpid()}.tmp{target.suffix}")


class StagedFiles:
    """A set of output files written under temporary names and renamed into place
    together, once all of them are written.

    Used as a context manager: :meth:`path` gives the name to write each target under;
    a block that ends normally renames them all (in the order asked, so the file that
    marks a set complete, asked last, appears last); one that raises removes them, the
    targets untouched. ``where`` names the output in a message that cannot tell which
    file failed.
    """

    def __init__(self, where: str | Path) -> None:
        self.where = str(where)
        self._pending: list[tuple[Path, Path]] = []

    def path(self, target: str | Path) -> Path:
        """Where to write ``target``: a temporary beside it; ``target`` itself when it
        exists and is no regular file (``/dev/null``, a FIFO: written in place)."""
        final = Path(os.path.realpath(target))  # a link keeps pointing at the file
        if final.exists() and not final.is_file():
            return Path(target)
        tmp = _temporary(final)
        self._pending.append((tmp, final))
        return tmp

    def failure(self, err: OSError) -> OutputError:
        """``err`` as one line naming the target that failed (or ``where``)."""
        named = str(err.filename) if err.filename else ""
        for tmp, final in self._pending:
            if named == str(tmp):
                named = str(final)
        return OutputError(f"{named or self.where}: cannot write: {os_reason(err)}")

    def commit(self) -> None:
        try:
            for tmp, final in self._pending:
                if final.is_file():  # the file a user restricted stays restricted
                    shutil.copymode(final, tmp)
                os.replace(tmp, final)
        except OSError as err:
            raise self.failure(err) from err
        finally:
            self.discard()

    def discard(self) -> None:
        for tmp, _ in self._pending:
            with suppress(OSError):
                tmp.unlink(missing_ok=True)
        self._pending.clear()

    def __enter__(self) -> StagedFiles:
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        err: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if err is None:
            self.commit()
            return
        failure = self.failure(err) if isinstance(err, OSError) else None
        self.discard()  # also on Ctrl-C: no temporary left behind
        if failure is not None:
            raise failure from err


@contextmanager
def atomic_path(target: str | Path) -> Iterator[Path]:
    """The name to write ``target`` under, renamed to it when the block ends normally
    (:class:`StagedFiles` of one file)."""
    with StagedFiles(target) as staged:
        yield staged.path(target)
