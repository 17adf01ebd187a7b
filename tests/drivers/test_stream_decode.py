"""Block and label messages sliced from their wire bytes read as their protobuf classes do."""

from __future__ import annotations

import numpy as np
import pytest

from tracksense.drivers.recording import topics, wire
from tracksense.drivers.recording.schemas import field_numbers, message_class


def _label_bytes(**fields: object) -> bytes:
    return message_class(topics.SCHEMA_LABEL)(**fields).SerializeToString()


@pytest.mark.parametrize(
    "fields",
    [
        {"t_ns": 1_700_000_000_123_456_789, "label": "sand", "source": "operator"},
        {"t_ns": -5, "label": "boue glacée"},  # negative time, non-ASCII text
        {"label": "gravel"},  # t_ns absent: 0
        {"t_ns": 42},  # label absent: ""
        {},
    ],
)
def test_label_read_from_its_wire_bytes_equals_its_protobuf_class(fields) -> None:
    data = _label_bytes(**fields)
    m = message_class(topics.SCHEMA_LABEL).FromString(data)
    numbers = field_numbers(topics.SCHEMA_LABEL)
    assert wire.decode_label(data, numbers["t_ns"], numbers["label"]) == (m.t_ns, m.label)


def test_label_cut_short_or_not_utf8_is_damage() -> None:
    numbers = field_numbers(topics.SCHEMA_LABEL)
    data = _label_bytes(t_ns=7, label="sand")
    with pytest.raises(ValueError):
        wire.decode_label(data[:5], numbers["t_ns"], numbers["label"])  # inside the time field
    bad = bytes([0x12, 2, 0xFF, 0xFE])  # field 2, length 2, not UTF-8
    with pytest.raises(ValueError):
        wire.decode_label(bad, numbers["t_ns"], numbers["label"])


def test_block_columns_are_its_protobuf_fields_and_long_columns_keep_their_length() -> None:
    cls = message_class(topics.SCHEMA_IMU_BLOCK)
    n = 300  # 2400-byte columns: a length of two varint bytes and one of three below
    rng = np.random.default_rng(1)
    t = np.arange(n, dtype=np.int64) * 2_500_000
    acc = rng.normal(size=n)
    data = cls(t_ns=t.tolist(), acc_x=acc.tolist(), dropped=3).SerializeToString()
    varints: dict[int, int] = {}
    got_t, cols = wire.decode_block(topics.SCHEMA_IMU_BLOCK, data, varints)
    np.testing.assert_array_equal(got_t, t)
    np.testing.assert_array_equal(cols["acc_x"], acc)
    assert np.isnan(cols["acc_y"]).all() and len(cols["acc_y"]) == n  # absent: NaN
    assert varints[field_numbers(topics.SCHEMA_IMU_BLOCK)["dropped"]] == 3
    big = 20_000  # 160 kB columns: a three-byte length
    data = cls(t_ns=list(range(big)), gyro_z=[0.5] * big).SerializeToString()
    got_t, cols = wire.decode_block(topics.SCHEMA_IMU_BLOCK, data)
    assert len(got_t) == big and (cols["gyro_z"] == 0.5).all()
