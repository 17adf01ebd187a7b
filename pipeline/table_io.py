"""Feature tables on disk: ``extract``'s Parquet (or CSV) write and the reads of it.

:func:`write_result` writes the columns of an extraction straight to Parquet (no pandas);
:func:`write_table` / :func:`read_table` a DataFrame with the settings it carries. Before
the write, :func:`release_heap` and :func:`load_local_parquet` keep the process's peak down.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import TYPE_CHECKING

from tracksense.errors import TracksenseError
from tracksense.outputs import StagedFiles, atomic_path

if TYPE_CHECKING:
    import pandas as pd

    from tracksense.pipeline.extract import ExtractResult

__all__ = ["load_local_parquet", "read_table", "release_heap", "write_result", "write_table"]


def release_heap() -> None:
    """Return the C heap's free pages to the system (glibc ``malloc_trim``; elsewhere
    nothing). Freed numpy blocks stay in the heap as free pages otherwise, and count in the
    process's peak once the table writer's libraries are loaded on top of them."""
    import ctypes
    from contextlib import suppress

    with suppress(AttributeError, OSError):  # not glibc: its allocator returns pages itself
        ctypes.CDLL(None).malloc_trim(0)


# pyarrow.fs imports these at load when present (pyarrow.parquet imports pyarrow.fs); a
# build without them is one pyarrow supports (pyarrow.fs then says "not built with support")
_CLOUD_FILESYSTEMS = ("pyarrow._s3fs", "pyarrow._gcsfs", "pyarrow._azurefs", "pyarrow._hdfs")


def load_local_parquet() -> None:
    """Import pyarrow.parquet for writing a local file, without pyarrow's cloud filesystems.

    ``extract`` writes to a local path (checked up front), but ``import pyarrow.parquet``
    loads S3 (the AWS SDK's library), GCS, Azure and HDFS support too: ~3.3 MiB at its
    peak and ~0.5 MiB more of their teardown at exit. They are marked absent while it
    loads (a ``None`` in ``sys.modules`` makes their import fail, as on a build without
    them) and unmarked after, so a later direct import still works. Arrow's allocator is
    chosen here too, before it loads (the C heap, see
    :func:`~tracksense.pipeline.feature_columns.write_parquet`). Nothing once pyarrow.fs
    is loaded. For a process that writes and exits (the CLI), not a library call.
    """
    import os

    if "pyarrow.fs" in sys.modules:
        return
    os.environ.setdefault("ARROW_DEFAULT_MEMORY_POOL", "system")
    marked = [m for m in _CLOUD_FILESYSTEMS if m not in sys.modules]
    for name in marked:
        sys.modules[name] = None  # type: ignore[assignment]
    try:
        import pyarrow.parquet  # noqa: F401
    finally:
        for name in marked:
            if sys.modules.get(name, 0) is None:
                del sys.modules[name]


def write_table(table: pd.DataFrame, out: str | Path) -> Path:
    """Write a feature table as Parquet (default) or CSV, by the file suffix.

    A Parquet file carries the table's extraction settings in its schema metadata
    (:func:`~tracksense.features.table.settings_metadata`); a CSV file cannot. Written
    under a temporary name and renamed when whole (:func:`~tracksense.outputs.atomic_path`).
    """
    path = Path(out)
    if path.suffix.lower() not in (".csv", ".parquet", ".pq"):
        raise TracksenseError(f"{path}: output must end in .parquet or .csv")
    with atomic_path(path) as tmp:
        _write_frame(table, tmp)
    return path


def _write_frame(table: pd.DataFrame, path: Path) -> None:
    if path.suffix.lower() == ".csv":
        table.to_csv(path, index=False)
        return
    import pyarrow as pa
    import pyarrow.parquet as pq

    from tracksense.features.table import settings_metadata, table_settings

    arrow = pa.Table.from_pandas(table, preserve_index=False)
    settings = table_settings(table)
    if settings is not None:
        meta = {**(arrow.schema.metadata or {}), **settings_metadata(settings)}
        arrow = arrow.replace_schema_metadata(meta)
    pq.write_table(arrow, path)


def write_result(result: ExtractResult, out: str | Path) -> Path:
    """Write the table of ``result`` as :func:`write_table` does; Parquet straight from the
    columns (pyarrow, no pandas: :func:`~tracksense.pipeline.feature_columns.write_parquet`)
    when they allow it."""
    from tracksense.pipeline.feature_columns import write_parquet

    path = Path(out)
    if path.suffix.lower() in (".parquet", ".pq"):
        with StagedFiles(path) as staged:
            if write_parquet(result.parts, staged.path(path), result.settings):
                return path
            staged.discard()  # nothing written: the DataFrame's write below
    return write_table(result.table, path)


def read_table(path: str | Path) -> pd.DataFrame:
    """Read a feature table written by :func:`write_table`, with the settings it carries
    (:func:`~tracksense.features.table.table_settings`)."""
    import pandas as pd

    from tracksense.features.table import attach_settings, read_table_settings
    from tracksense.inputs import regular_file

    p = regular_file(path, "feature table", TracksenseError)  # a FIFO or folder named, no hang
    try:
        if p.suffix.lower() == ".csv":
            text = ("recording", "label", "maneuver", "invalid_reason", "nan_reasons")
            table = pd.read_csv(p, dtype={c: str for c in text}, keep_default_na=True)
            for c in text:
                if c in table:  # an empty text cell is "", not missing
                    table[c] = table[c].fillna("").astype(object)
            return table
        table = pd.read_parquet(p)
    except Exception as err:  # pyarrow/pandas raise many types on a damaged file
        raise TracksenseError(f"{p}: not a readable feature table ({type(err).__name__})") from err
    return attach_settings(table, read_table_settings(p))
