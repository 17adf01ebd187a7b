"""``output_lock`` on a file system that cannot lock (NFSv3 without lockd, some FUSE/CIFS/9p
mounts: ``flock`` fails with ENOLCK, EOPNOTSUPP or ENOSYS): the session goes on unlocked
with one warning line, and no handle or empty partial is left on an error path."""

from __future__ import annotations

import errno
import fcntl
import os

import pytest

from tracksense.pipeline import output_lock


def _no_flock(code: int):
    def flock(fd: int, op: int) -> None:
        raise OSError(code, os.strerror(code))

    return flock


def _open_fds() -> set[str]:
    return set(os.listdir("/proc/self/fd"))


@pytest.mark.parametrize("code", [errno.ENOLCK, errno.EOPNOTSUPP, errno.ENOSYS])
def test_a_file_system_without_flock_runs_unlocked_with_one_warning(
    tmp_path, capsys, code, monkeypatch
):
    monkeypatch.setattr(fcntl, "flock", _no_flock(code))
    out = tmp_path / "run.mcap"
    before = _open_fds()
    lock = output_lock.lock_output(out)
    assert lock is not None and lock.unlocked and lock.partial.exists()
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cannot lock" in err[0] and "not detected" in err[0], err
    assert str(out) in err[0]
    assert output_lock.output_busy(lock.partial) is False  # no lock to see: not busy
    lock.release(remove=True)
    assert _open_fds() == before and sorted(tmp_path.iterdir()) == []


def test_another_flock_error_closes_the_handle_and_removes_the_new_partial(tmp_path, monkeypatch):
    monkeypatch.setattr(fcntl, "flock", _no_flock(errno.EIO))
    out = tmp_path / "run.mcap"
    before = _open_fds()
    with pytest.raises(OSError) as got:
        output_lock.lock_output(out)
    assert got.value.errno == errno.EIO
    assert _open_fds() == before and sorted(tmp_path.iterdir()) == []


def test_record_on_a_file_system_without_flock_writes_its_recording(tmp_path, capsys, monkeypatch):
    from tracksense.drivers.recording.reader import read_recording
    from tracksense.pipeline.cli import main

    monkeypatch.setattr(fcntl, "flock", _no_flock(errno.ENOLCK))
    out = tmp_path / "nolock.mcap"
    code = main(["record", "--sim", "sand", "--duration", "1", "--quiet", "-o", str(out)])
    err = capsys.readouterr().err
    assert code == 0 and "Traceback" not in err, err
    assert sum("cannot lock" in line for line in err.splitlines()) == 1
    assert read_recording(out).duration_s > 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["nolock.mcap"]
