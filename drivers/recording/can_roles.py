"""Whether the DBC messages the vehicle's roles (``can.signals``) are mapped to have frames
in an imported CAN log that decode. A side's current and its speed (or encoder count) are
what the features need: a message giving one of them with nothing decodable refuses the
import. Any other role (voltage, ...) is not used downstream: it stays NaN, said once."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from tracksense.config import VehicleConfig
from tracksense.drivers.samples import CanFrameBlock
from tracksense.errors import RecordingError

__all__ = ["NEEDED_ROLE_PREFIXES", "check_roles_decoded"]

NEEDED_ROLE_PREFIXES = ("current_", "speed_", "encoder_")


def check_roles_decoded(
    path: str | Path, frames: CanFrameBlock, config: VehicleConfig, db: Any
) -> list[str]:
    """The warnings for messages of optional roles without decodable frames (each role NaN
    throughout); a message of a needed role (current, speed, encoder) without them refused
    in one line naming the message, its id, its roles and the frames it has."""
    from tracksense.drivers.can_bus import resolve_roles

    roles: dict[Any, list[str]] = {}
    mapped = resolve_roles(config, db)
    for role, (message, _signal) in mapped.items():
        side = role.partition("_")[2]
        if role.startswith("encoder_") and f"speed_{side}" in mapped:
            continue  # the decoder takes the measured speed, not the count
        roles.setdefault(message, []).append(role)
    notes = []
    for message, names in roles.items():
        mine = (frames.arbitration_id == message.frame_id) & (
            frames.is_extended == bool(message.is_extended_frame)
        )
        n = int(mine.sum())
        short = int((frames.dlc[mine] < message.length).sum())
        if n and short < n:
            continue
        ext = " extended" if message.is_extended_frame else ""
        what = (
            "has no frame in the log"
            if n == 0
            else f"has {n} frames, all undecodable ({short} decode errors: shorter than its "
            f"{message.length} bytes)"
        )
        head = (
            f"DBC message {message.name} (id 0x{message.frame_id:x}{ext}) of "
            f"{config.can.dbc}, which gives {', '.join(names)}, {what}"
        )
        if any(r.startswith(NEEDED_ROLE_PREFIXES) for r in names):
            raise RecordingError(
                f"{path}: {head}: map the role (can.signals) to a message the log carries"
            )
        notes.append(f"{head}: {', '.join(names)} left NaN")
    return notes
