"""Property: any bytes through the reader give data or a tracksense error, never another
exception; what is read never outgrows the file (memory follows the data)."""

from __future__ import annotations

import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from recording_factory import HALF_S, T0, write_blocks

from tracksense.drivers.recording.reader import read_recording
from tracksense.drivers.recording.recovery import inspect_recording, recover_recording
from tracksense.errors import TracksenseError

MCAP_MAGIC = b"\x89MCAP0\r\n"


@pytest.fixture(scope="module")
def base(vehicle, tmp_path_factory) -> bytes:
    """A valid 4 s recording (8 chunks), the seed of the mutations."""
    path = tmp_path_factory.mktemp("base") / "base.mcap"
    write_blocks(path, vehicle, [T0 + b * HALF_S for b in range(8)])
    return path.read_bytes()


def _mutate(data: bytes, edits: list[tuple[str, float, bytes]]) -> bytes:
    out = bytearray(data)
    for kind, where, payload in edits:
        i = min(int(where * len(out)), max(len(out) - 1, 0))
        if kind == "flip" and out:
            out[i] ^= payload[0] if payload and payload[0] else 0x01
        elif kind == "overwrite":
            out[i : i + len(payload)] = payload
        elif kind == "insert":
            out[i:i] = payload
        elif kind == "delete":
            del out[i : i + max(1, len(payload))]
        elif kind == "truncate":
            del out[i:]
    return bytes(out)


EDITS = st.lists(
    st.tuples(
        st.sampled_from(["flip", "overwrite", "insert", "delete", "truncate"]),
        st.floats(0.0, 1.0),
        st.binary(min_size=1, max_size=16),
    ),
    min_size=1,
    max_size=4,
)


def _through_the_reader(data: bytes, *, extract: bool = False) -> None:
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "x.mcap"
        path.write_bytes(data)
        for allow in (False, True):
            try:
                rec = read_recording(path, allow_unfinished=allow)
            except TracksenseError as err:
                assert "\n" not in str(err)
                event(f"read (allow_unfinished={allow}): refused")
            else:
                event(f"read (allow_unfinished={allow}): data, {bool(rec.warnings)=}")
                # every sample came from the file: 8 bytes of time each at least
                assert 8 * (len(rec.imu) + len(rec.motors)) <= len(data)
        try:
            report = inspect_recording(path)
        except TracksenseError as err:
            assert "\n" not in str(err)
        else:
            assert sum(s.samples for s in report.streams) * 8 <= len(data)
            try:  # a recovered copy is a finished file with no damaged chunk
                fixed = recover_recording(path, Path(folder) / "fixed.mcap")
            except TracksenseError as err:
                assert "\n" not in str(err)
            else:
                assert fixed.finished and not fixed.damaged
        if extract:
            from tracksense.pipeline.extract_recording import extract_recording

            try:
                extract_recording(path, window_s=1.0, hop_s=0.5)
            except TracksenseError as err:
                assert "\n" not in str(err)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.binary(max_size=512), st.booleans())
def test_random_bytes(data: bytes, with_magic: bool):
    _through_the_reader(MCAP_MAGIC + data if with_magic else data)


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(edits=EDITS)
def test_mutated_recordings(base: bytes, edits):
    _through_the_reader(_mutate(base, edits))


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(edits=EDITS)
def test_mutated_recordings_extract(base: bytes, edits):
    _through_the_reader(_mutate(base, edits), extract=True)


def _decoded(schema: str, data: bytes, names: frozenset[str] | None) -> object:
    """decode_block's (t, columns, varints) of ``data``, or the ValueError's text."""
    from tracksense.drivers.recording import wire

    varints: dict[int, int] = {}
    try:
        t, cols = wire.decode_block(schema, data, varints, names)
    except ValueError as err:
        return str(err)
    return t.tolist(), {c: v.tobytes() for c, v in cols.items()}, varints


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    imu=st.booleans(),
    some=st.booleans(),
    flips=st.lists(st.tuples(st.integers(0, 10**6), st.integers(1, 255)), max_size=3),
)
def test_block_plans_decode_as_a_fresh_parse(seed: int, imu: bool, some: bool, flips) -> None:
    """Blocks of one length and framing (other values, other ``dropped``), then a copy with
    bytes flipped: decoded with the plans the earlier blocks left, each gives what a parse
    of its own gives (columns, varints, or the same error)."""
    import numpy as np

    from tracksense.drivers.recording import topics, wire
    from tracksense.drivers.recording.schemas import message_class, wire_layout

    rng = np.random.default_rng(seed)
    schema = topics.SCHEMA_IMU_BLOCK if imu else topics.SCHEMA_MOTOR_BLOCK
    kinds = {name: np.dtype(dt).kind for name, dt in wire_layout(schema).values()}
    layout = [name for name in kinds if name != "t_ns"]
    present = [c for c in layout if rng.random() < 0.7]
    n = int(rng.integers(1, 40))
    blocks = []
    for _ in range(3):
        fields: dict[str, object] = {"t_ns": np.cumsum(rng.integers(1, 9, n)).tolist()}
        for c in present:
            whole = kinds[c] in "iu"  # counters, device times, fault words
            fields[c] = (rng.integers(0, 2**31, n) if whole else rng.normal(size=n)).tolist()
        if imu:
            fields["dropped"] = int(rng.integers(0, 2))  # 0 is not written: another framing
        blocks.append(message_class(schema)(**fields).SerializeToString())
    mutated = bytearray(blocks[-1])
    for at, x in flips:
        mutated[at % len(mutated)] ^= x
    blocks.append(bytes(mutated))
    names = frozenset(rng.choice(layout, 3, replace=False).tolist()) if some else None
    fresh = []
    for data in blocks:
        wire._PLANS.clear()
        fresh.append(_decoded(schema, data, names))
    wire._PLANS.clear()
    assert [_decoded(schema, data, names) for data in blocks] == fresh
