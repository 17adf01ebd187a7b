"""Protobuf schemas of the recording, built in code so no protoc step is needed.

Each decoded stream is stored as *blocks*: one message holds the samples of a short span of
data time (0.5 s from :class:`~tracksense.drivers.logger.StreamLogger`, which the recorder,
live and the simulator use; a CSV layout's ``block_s`` on import), column-wise as packed
repeated fields. The MCAP file carries the full FileDescriptorSet of every schema,
so the ``mcap`` CLI and Foxglove decode it without tracksense. The equivalent ``.proto`` text
is in docs/recording-format.md.
"""

from __future__ import annotations

from functools import cache
from typing import Any

from tracksense.drivers.recording import topics

__all__ = ["field_numbers", "message_class", "schema_names"]

# (name, type, label) per field, in field-number order. Types are FieldDescriptorProto names.
_SCHEMAS: dict[str, list[tuple[str, str, str]]] = {
    "CanFrameBlock": [
        ("channel", "string", "optional"),
        ("t_ns", "sfixed64", "repeated"),
        ("arbitration_id", "fixed32", "repeated"),
        ("is_extended", "bool", "repeated"),
        ("dlc", "uint32", "repeated"),
        # dlc-sized payloads are concatenated into one bytes field, 8 bytes a frame
        ("data", "bytes", "optional"),
    ],
    "SerialBlock": [
        ("port", "string", "optional"),
        ("t_ns", "sfixed64", "repeated"),
        ("length", "uint32", "repeated"),
        ("data", "bytes", "optional"),
    ],
    "MotorBlock": [
        ("t_ns", "sfixed64", "repeated"),
        ("current_left", "double", "repeated"),
        ("current_right", "double", "repeated"),
        ("sprocket_speed_left", "double", "repeated"),
        ("sprocket_speed_right", "double", "repeated"),
        ("track_speed_left", "double", "repeated"),
        ("track_speed_right", "double", "repeated"),
        ("voltage", "double", "repeated"),
        ("fault", "fixed32", "repeated"),
    ],
    "ImuBlock": [
        ("t_ns", "sfixed64", "repeated"),
        ("device_t_ns", "sfixed64", "repeated"),
        ("packet_counter", "sfixed64", "repeated"),
        ("acc_x", "double", "repeated"),
        ("acc_y", "double", "repeated"),
        ("acc_z", "double", "repeated"),
        ("gyro_x", "double", "repeated"),
        ("gyro_y", "double", "repeated"),
        ("gyro_z", "double", "repeated"),
        ("quat_w", "double", "repeated"),
        ("quat_x", "double", "repeated"),
        ("quat_y", "double", "repeated"),
        ("quat_z", "double", "repeated"),
        ("dropped", "uint32", "optional"),
    ],
    "TerrainLabel": [
        ("t_ns", "sfixed64", "optional"),
        ("label", "string", "optional"),
        ("source", "string", "optional"),
    ],
    "Classification": [
        ("t_ns", "sfixed64", "optional"),
        ("t_start_ns", "sfixed64", "optional"),
        ("t_end_ns", "sfixed64", "optional"),
        ("label", "string", "optional"),
        ("classes", "string", "repeated"),
        ("probabilities", "double", "repeated"),
        ("valid", "bool", "optional"),
        ("reason", "string", "optional"),
        ("model", "string", "optional"),
    ],
}

# Packed fixed-width fields are contiguous little-endian arrays on the wire; the reader
# slices them straight into numpy (see reader._columns_from_wire).
FIXED_DTYPES = {"double": "<f8", "sfixed64": "<i8", "fixed32": "<u4"}

_SCHEMA_BY_FULL_NAME = {f"{topics.SCHEMA_PACKAGE}.{name}": name for name in _SCHEMAS}


def wire_layout(full_name: str) -> dict[int, tuple[str, str]]:
    """Field number -> (name, numpy dtype) of the packed fixed-width fields of a schema."""
    fields = _SCHEMAS[_SCHEMA_BY_FULL_NAME[full_name]]
    return {
        number: (name, FIXED_DTYPES[type_name])
        for number, (name, type_name, label) in enumerate(fields, start=1)
        if label == "repeated" and type_name in FIXED_DTYPES
    }


def field_numbers(full_name: str) -> dict[str, int]:
    """Field name -> number of a schema (no protobuf runtime needed)."""
    fields = _SCHEMAS[_SCHEMA_BY_FULL_NAME[full_name]]
    return {name: number for number, (name, _, _) in enumerate(fields, start=1)}


def schema_names() -> list[str]:
    return list(_SCHEMA_BY_FULL_NAME)


@cache
def _pool() -> Any:
    from google.protobuf import descriptor_pb2, descriptor_pool

    fdp = descriptor_pb2.FileDescriptorProto(
        name="tracksense/v1/recording.proto", package=topics.SCHEMA_PACKAGE, syntax="proto3"
    )
    types = descriptor_pb2.FieldDescriptorProto
    for msg_name, fields in _SCHEMAS.items():
        msg = fdp.message_type.add(name=msg_name)
        for number, (name, type_name, label) in enumerate(fields, start=1):
            f = msg.field.add(name=name, number=number)
            f.type = types.Type.Value(f"TYPE_{type_name.upper()}")
            f.label = types.LABEL_REPEATED if label == "repeated" else types.LABEL_OPTIONAL
    pool = descriptor_pool.DescriptorPool()
    pool.Add(fdp)
    return pool


@cache
def message_class(full_name: str) -> Any:
    """The generated protobuf class of schema ``full_name`` (e.g. topics.SCHEMA_IMU_BLOCK)."""
    from google.protobuf import message_factory

    if full_name not in _SCHEMA_BY_FULL_NAME:
        raise KeyError(full_name)
    return message_factory.GetMessageClass(_pool().FindMessageTypeByName(full_name))
