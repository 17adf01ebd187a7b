"""The feature table as numpy columns: RowStore blocks and the pyarrow writer."""

from __future__ import annotations

import numpy as np
import pyarrow.parquet as pq

from tracksense.pipeline import feature_columns as fc


def _rows(n: int, start: int = 0) -> list[dict[str, object]]:
    rng = np.random.default_rng(start)
    out = []
    for i in range(start, start + n):
        out.append(
            {
                "recording": "run",
                "nan_reasons": f"r{i % 7}" if i % 3 else "",
                "n_imu": np.int64(4000 + i),
                "valid": np.bool_(i % 5 != 0),
                "acc_z_std": np.float64(rng.normal()),
                "mu_r": None if i % 4 == 0 else float(i) / 7.0,
            }
        )
    return out


def test_row_store_blocks_equal_columns_built_from_the_rows() -> None:
    names = ("recording", "nan_reasons", "n_imu", "valid", "acc_z_std", "mu_r")
    store = fc.RowStore(names)
    rows: list[dict[str, object]] = []
    # batches that straddle block edges, and more than one block
    for size in (3, fc.BLOCK_ROWS - 2, 5, fc.BLOCK_ROWS + 7, 1):
        batch = _rows(size, start=len(rows))
        store.add(batch)
        rows += batch
    assert store.n == len(rows) > 2 * fc.BLOCK_ROWS
    got = store.columns()
    for c in names:
        want = fc._column(c, [r[c] for r in rows])
        assert got[c].dtype == want.dtype, c
        if want.dtype == np.float64:
            np.testing.assert_array_equal(got[c], want)  # NaN where None
        else:
            assert got[c].tolist() == want.tolist(), c
    assert np.isnan(got["mu_r"][0]) and got["n_imu"][-1] == 4000 + len(rows) - 1
    store.add(_rows(2, start=len(rows)))  # more rows after the columns were taken
    assert len(store.columns()["acc_z_std"]) == len(rows) + 2


def test_row_store_without_rows_gives_empty_typed_columns() -> None:
    got = fc.RowStore(("n_imu", "valid", "acc_z_std")).columns()
    assert [got[c].dtype for c in ("n_imu", "valid", "acc_z_std")] == [np.int64, bool, float]
    assert all(len(v) == 0 for v in got.values())


def test_write_parquet_of_several_parts_holds_their_rows_in_order(tmp_path) -> None:
    names = ("recording", "nan_reasons", "n_imu", "valid", "acc_z_std", "mu_r", "t_start")
    parts = []
    for k, n in enumerate((5, 600, 3)):
        store = fc.RowStore(names)
        store.add([{**r, "t_start": float(i)} for i, r in enumerate(_rows(n, start=100 * k))])
        parts.append(fc.FeatureColumns(store.columns()))
    path = tmp_path / "t.parquet"
    assert fc.write_parquet(parts, path, None)
    table = pq.read_table(path)
    assert table.num_rows == 608
    for c in names:
        want = np.concatenate([p.columns[c] for p in parts])
        got = table.column(c).to_numpy(zero_copy_only=False)
        if want.dtype == np.float64:
            np.testing.assert_array_equal(got, want)
        else:
            assert got.tolist() == want.tolist(), c
