"""The tracksense error tree: one root, a few precise subclasses.

Every error a user can cause (bad file, bad config, bad table, hardware gone) is one of
these, and the CLI prints it as one line. Anything else is a bug and keeps its traceback.
"""

from __future__ import annotations

__all__ = [
    "ConfigError",
    "DriverError",
    "FeatureError",
    "ModelError",
    "ProtocolError",
    "RecordingError",
    "TracksenseError",
    "UsageError",
]


class TracksenseError(Exception):
    """Root of every error tracksense raises on purpose."""


class ConfigError(TracksenseError, ValueError):
    """A vehicle/layout configuration is malformed: unknown key, bad value, missing file."""


class RecordingError(TracksenseError):
    """A recording cannot be read: not MCAP, truncated, missing a stream, bad schema."""


class DriverError(TracksenseError):
    """Hardware is unreachable or failed: bus off, adapter unplugged, port gone."""


class ProtocolError(DriverError):
    """Bytes or frames on a bus do not follow their protocol."""


class FeatureError(TracksenseError, ValueError):
    """A feature table or signal is unusable: missing columns, wrong shape."""


class ModelError(TracksenseError):
    """A model file is foreign, tampered with or incompatible, or a model is misused."""


class UsageError(TracksenseError):
    """Options that cannot go together, or one that needs another (the CLI exits 2)."""
