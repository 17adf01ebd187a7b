"""A feature table as numpy columns: gathered as the windows come, written without pandas.

``tracksense extract`` of a long recording holds one row per window until the end. Kept as
dicts of numpy scalars (what the extractor returns), a row costs ~8 KB and the table grows
by tens of MiB over hours; kept as columns it costs 8 bytes a number. Importing pandas only
to write the table would cost ~45 MiB more than the rest of ``extract`` together, so the
Parquet file is written from the columns with pyarrow; :meth:`FeatureColumns.frame` gives the
``pandas.DataFrame`` :func:`~tracksense.pipeline.extract_recording.extract_recording`
always returned (the same values, dtypes and settings).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["FeatureColumns", "RowStore", "write_parquet"]

_INT_COLUMNS = ("n_imu", "n_motor")
_BOOL_COLUMNS = ("valid",)
BLOCK_ROWS = 1024  # rows of one numeric block (~0.9 MB for the contract's ~110 numbers)
ROW_GROUP = 512  # rows of a Parquet row group: the writer's memory is about one of them


class RowStore:
    """Window rows (dicts) gathered as they come: the numbers in 2-D float blocks of
    :data:`BLOCK_ROWS` rows, text in lists, joined into columns once at the end.

    A few large blocks instead of many small arrays, and one object per distinct text (a
    window's reasons are a few strings repeated): the table is what stays in memory from the
    extraction, and small long-lived objects between its freed temporaries would keep their
    heap pages and allocator pools from going back (and small arrays cost a copy at every
    merge). Whether a column holds text is decided by its first row (as :func:`_column`
    decides for a list of values).
    """

    def __init__(self, names: Sequence[str]) -> None:
        self.names = tuple(names)
        self._numeric: list[str] | None = None  # known from the first row
        self._text: dict[str, list[Any]] = {}
        self._canon: dict[Any, Any] = {}  # the first of equal texts, kept for all of them
        self._full: list[np.ndarray] = []  # filled blocks (numeric column, row)
        self._open: np.ndarray | None = None  # the block filling, ``_used`` rows in use
        self._used = 0
        self.n = 0

    def add(self, rows: list[dict[str, Any]]) -> None:
        if not rows:
            return
        if self._numeric is None:
            first = rows[0]
            self._text = {c: [] for c in self.names if isinstance(first[c], str)}
            self._numeric = [c for c in self.names if c not in self._text]
        canon = self._canon
        for c, values in self._text.items():  # one object per distinct text (see above)
            values.extend(canon.setdefault(r[c], r[c]) for r in rows)
        # None or a NumPy scalar as in _column: a float each (NaN for None)
        got = np.array([[r[c] for c in self._numeric] for r in rows], dtype=np.float64).T
        done = 0
        while done < got.shape[1]:
            if self._open is None:
                self._open, self._used = np.empty((len(self._numeric), BLOCK_ROWS)), 0
            k = min(BLOCK_ROWS - self._used, got.shape[1] - done)
            self._open[:, self._used : self._used + k] = got[:, done : done + k]
            self._used += k
            done += k
            if self._used == BLOCK_ROWS:
                self._full.append(self._open)
                self._open = None
        self.n += len(rows)

    def columns(self) -> dict[str, np.ndarray]:
        if self._numeric is None:
            return {c: _column(c, []) for c in self.names}
        parts = self._full + ([self._open[:, : self._used]] if self._open is not None else [])
        numbers = np.concatenate(parts, axis=1)  # one allocation for every column
        self._full, self._open = [numbers], None
        index = {c: i for i, c in enumerate(self._numeric)}
        out: dict[str, np.ndarray] = {}
        for c in self.names:
            if c in self._text:
                out[c] = _column(c, self._text[c])
            elif c in _INT_COLUMNS:  # counts: exact in a float64
                out[c] = numbers[index[c]].astype(np.int64)
            elif c in _BOOL_COLUMNS:
                out[c] = numbers[index[c]] != 0.0
            else:
                out[c] = numbers[index[c]]
        return out


def _column(name: str, values: list[Any]) -> np.ndarray:
    if name in _INT_COLUMNS:
        return np.asarray(values, dtype=np.int64)
    if name in _BOOL_COLUMNS:
        return np.asarray(values, dtype=bool)
    if values and isinstance(values[0], str):
        return np.asarray(values, dtype=object)
    return np.asarray(values, dtype=np.float64)


@dataclass
class FeatureColumns:
    """The feature table of one recording: columns in table order, and its settings
    (:class:`~tracksense.features.table.TableSettings`) when known."""

    columns: dict[str, np.ndarray]
    settings: Any = None
    context: tuple[str, ...] = ()  # causal-context columns (after the contract columns)
    labelled: bool = False  # label, label_fraction and label_mixed set from the messages
    df: Any = None  # the DataFrame it came from (a ROS 2 bag's), if any

    def __len__(self) -> int:
        return len(self.columns["t_start"]) if "t_start" in self.columns else 0

    @property
    def recording(self) -> str:
        rec = self.columns.get("recording")
        return str(rec[0]) if rec is not None and len(rec) else ""

    def frame(self) -> Any:
        """The ``pandas.DataFrame`` (contract columns typed as
        :func:`~tracksense.features.table.rows_to_frame` types them)."""
        if self.df is not None:
            return self.df
        import pandas as pd

        from tracksense.features.table import CONTRACT_COLUMNS, attach_settings, rows_to_frame

        cols = self.columns
        table = rows_to_frame({c: cols[c] for c in CONTRACT_COLUMNS} if len(self) else [])
        if self.context:
            ctx = pd.DataFrame({n: np.asarray(cols[n], dtype=float) for n in self.context})
            table = pd.concat([table, ctx], axis=1)
        if self.labelled and len(self):
            table = table.copy()  # one block per dtype: new columns go in without a warning
            for c in ("label", "label_fraction", "label_mixed"):
                table[c] = cols[c]
        return attach_settings(table, self.settings)

    @classmethod
    def of_frame(cls, table: Any) -> FeatureColumns:
        """The columns of a DataFrame (a ROS 2 bag's in-memory extraction)."""
        from tracksense.features.table import table_settings

        columns = {c: table[c].to_numpy() for c in table.columns}
        return cls(columns, table_settings(table), df=table)


def write_parquet(parts: list[FeatureColumns], path: str | Path, settings: Any) -> bool:
    """Write the rows of ``parts`` (same columns, in order) as one Parquet file with
    pyarrow, ``settings`` in its schema metadata. False (nothing written) when the parts
    differ in their columns or a text column holds other than text: the caller writes the
    DataFrame instead."""
    import os

    # Arrow picks its allocator when it loads: the C heap extraction has just freed, not
    # mimalloc's own arenas (~5 MiB more, which set_memory_pool below does not avoid: the
    # Parquet writer allocates through the C++ default pool too). No effect once loaded.
    os.environ.setdefault("ARROW_DEFAULT_MEMORY_POOL", "system")
    import pyarrow as pa
    import pyarrow.parquet as pq

    from tracksense.features.table import settings_metadata

    rows = [p for p in parts if len(p)]
    if not rows or any(list(p.columns) != list(rows[0].columns) for p in rows):
        return False
    arrays = []
    for name in rows[0].columns:  # one Arrow chunk per part, on its buffers (no copy)
        chunks = [_arrow(p.columns[name]) for p in rows]
        if any(c is None or c.type != chunks[0].type for c in chunks):
            return False
        arrays.append(pa.chunked_array(chunks))
    table = pa.Table.from_arrays(arrays, names=list(rows[0].columns))
    if settings is not None:
        table = table.replace_schema_metadata(settings_metadata(settings))
    # the writer allocates through the C heap (pyarrow loaded before us: its pool is set
    # here), a row group at a time; dictionary encoding adds a hash table per column
    pool = pa.default_memory_pool()
    try:
        pa.set_memory_pool(pa.system_memory_pool())
        pq.write_table(table, path, use_dictionary=False, row_group_size=ROW_GROUP)
    finally:
        pa.set_memory_pool(pool)
    return True


def _arrow(values: np.ndarray) -> Any:
    """An Arrow array of a float64, int64, bool or text column, built from its buffers
    (``pyarrow.array`` on numpy imports pandas to look for pandas types); None for others."""
    import pyarrow as pa

    n = len(values)
    if values.dtype == np.float64 or values.dtype == np.int64:
        kind = pa.float64() if values.dtype == np.float64 else pa.int64()
        return pa.Array.from_buffers(kind, n, [None, pa.py_buffer(np.ascontiguousarray(values))])
    if values.dtype == bool:
        bits = np.packbits(values, bitorder="little")
        return pa.Array.from_buffers(pa.bool_(), n, [None, pa.py_buffer(bits)])
    if values.dtype == object and all(isinstance(v, str) for v in values):
        data = [v.encode("utf-8") for v in values]
        offsets = np.zeros(n + 1, np.int64)
        np.cumsum([len(d) for d in data], out=offsets[1:])
        # Arrow's string has 32-bit offsets (what pandas writes); beyond them, large_string
        big = offsets[-1] >= 2**31
        kind = pa.large_string() if big else pa.string()
        offsets = offsets if big else offsets.astype(np.int32)
        buffers = [None, pa.py_buffer(offsets), pa.py_buffer(b"".join(data))]
        return pa.Array.from_buffers(kind, n, buffers)
    return None
