"""Vehicle configuration: one TOML file per vehicle, loaded and validated in one place.

Every physical constant the pipeline uses comes from here; none is written in code. A
config is a tree of frozen dataclasses. The loader walks the TOML table against the
dataclass fields, so an unknown key, a missing key or a bad value stops with one line that
names the key and the file.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
import tomllib
import types
import typing
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Literal

from tracksense.errors import ConfigError
from tracksense.inputs import control_character, regular_file
from tracksense.plausibility import check_vehicle_plausibility

__all__ = [
    "STATISTICS_RATE_FRACTION",
    "CanConfig",
    "ClassificationConfig",
    "DrivetrainConfig",
    "FeaturesConfig",
    "ImuConfig",
    "RosConfig",
    "SegmentationConfig",
    "SensorsConfig",
    "SuspensionConfig",
    "TracksConfig",
    "VehicleBody",
    "VehicleConfig",
    "bundled_vehicles",
    "load_vehicle_config",
]

DEFAULT_VEHICLE = "maxxii"

# Roles the pipeline needs from the CAN bus; a DBC maps its own signal names onto them.
CAN_ROLES = (
    "current_left",
    "current_right",
    "speed_left",
    "speed_right",
    "encoder_left",
    "encoder_right",
    "voltage",
)


def _positive(value: float) -> str | None:
    return None if value > 0 else "must be > 0"


def _non_negative(value: float) -> str | None:
    return None if value >= 0 else "must be >= 0"


def _fraction(value: float) -> str | None:
    return None if 0 < value <= 1 else "must be in (0, 1]"


# No vehicle sensor a skid-steer platform carries streams faster: an Xsens MTi outputs
# at most 2 kHz, and a CAN bus at 1 Mbit/s carries < 9000 eight-byte frames/s.
MAX_SENSOR_RATE_HZ = 10_000.0
# A vehicle file is a few kB of TOML; a larger one is not a vehicle file.
MAX_CONFIG_BYTES = 1 << 20
# A window or hop longer than a week is no terrain window (nor a nanosecond count an int64
# holds comfortably: 1e300 s overflows it).
MAX_WINDOW_S = 7 * 86400.0


def _sensor_rate(value: float) -> str | None:
    if not value > 0:
        return "must be > 0"
    return None if value <= MAX_SENSOR_RATE_HZ else f"must be <= {MAX_SENSOR_RATE_HZ:g} Hz"


def _dwell(value: float) -> str | None:
    # the persistence prior exp(-hop / dwell) must stay < 1: 1 holds the first terrain
    # forever (1e300 s gave exactly 1.0); a week is already no terrain patch
    if not value > 0:
        return "must be > 0"
    return None if value <= MAX_WINDOW_S else f"must be <= {MAX_WINDOW_S:g} s (a week)"


def _signal_bits(value: int) -> str | None:
    return None if 1 <= value <= 64 else "must be in [1, 64] (a CAN signal has <= 64 bits)"


def _check(fn: typing.Callable[[Any], str | None]) -> Any:
    return {"check": fn}


@dataclass(frozen=True)
class VehicleBody:
    """Rigid-body constants of the vehicle: required, as every constant the physics reads
    that is this vehicle's own (a default would be another vehicle's mass)."""

    name: str
    mass_kg: float = field(metadata=_check(_positive))
    gauge_m: float = field(metadata=_check(_positive))
    cg_height_m: float = field(metadata=_check(_positive))
    kind: Literal["tracked", "wheeled"] = "tracked"
    description: str = ""

    @property
    def weight_n(self) -> float:
        return self.mass_kg * 9.80665


@dataclass(frozen=True)
class DrivetrainConfig:
    """Sprocket (or wheel), gearbox and DC-motor constants, per side."""

    sprocket_radius_m: float = field(metadata=_check(_positive))
    gear_ratio: float = field(metadata=_check(_positive))
    torque_constant_nm_per_a: float = field(metadata=_check(_positive))
    no_load_current_a: float = field(metadata=_check(_non_negative))
    efficiency: float = field(default=0.8, metadata=_check(_fraction))
    encoder_counts_per_rev: int = field(default=4096, metadata=_check(_positive))
    nominal_voltage_v: float = field(default=12.0, metadata=_check(_positive))


@dataclass(frozen=True)
class TracksConfig:
    """Ground-contact geometry of one track (or the wheel pair of one side).

    ``contact_length_m`` is the length over which the side bears on the ground: a track's
    contact length, the lever arm of the turning resistance. On wheels the load sits in
    one short patch per wheel, so the ground takes shear and sinkage over
    ``ground_contact_length_m`` (the patches' summed length per side) while the turning
    arm spans the wheelbase; unset, the two are the same (a track).
    """

    contact_length_m: float = field(metadata=_check(_positive))
    width_m: float = field(metadata=_check(_positive))
    pitch_m: float = field(default=0.075, metadata=_check(_positive))
    ground_contact_length_m: float | None = field(default=None, metadata=_check(_positive))

    @property
    def ground_length_m(self) -> float:
        """Length per side in contact with the ground [m] (shear, sinkage, area)."""
        g = self.ground_contact_length_m
        return self.contact_length_m if g is None else g


@dataclass(frozen=True)
class SuspensionConfig:
    """Per-track suspension (seed 002 eqs. 1-4); springs only, no dampers."""

    spring_stiffness_n_per_m: float = field(metadata=_check(_positive))
    linkage_mass_kg: float = field(metadata=_check(_positive))
    linkage_length_m: float = field(metadata=_check(_positive))
    idle_wheel_radius_m: float = field(metadata=_check(_positive))
    idle_wheel_mass_kg: float = field(metadata=_check(_positive))
    natural_frequency_hz: float = field(default=15.0, metadata=_check(_positive))
    damping_ratio: float = field(default=0.05, metadata=_check(_non_negative))


@dataclass(frozen=True)
class SensorsConfig:
    """Nominal sample rates [Hz]: what the hardware is set to (the recorder and simulator
    use them). The extractor judges a recording at the rates its timestamps show and warns
    when they are more than 10 % off these (tracksense.features.rates)."""

    imu_rate_hz: float = field(default=400.0, metadata=_check(_sensor_rate))
    motor_rate_hz: float = field(default=100.0, metadata=_check(_sensor_rate))


@dataclass(frozen=True)
class CanConfig:
    """The CAN adapter and how to decode what it carries."""

    interface: str = "virtual"
    channel: str = "tracksense0"
    bitrate: int = field(default=500_000, metadata=_check(_positive))
    dbc: str = "tracksense_dual_dc.dbc"
    # role -> "Message.Signal" in the DBC; see CAN_ROLES.
    signals: dict[str, str] = field(default_factory=dict)
    speed_unit: Literal["rad/s", "rpm", "rev/s", "m/s"] = "rad/s"
    # Speed or encoder signals measured on the motor shaft, before the gearbox.
    speed_on_motor_shaft: bool = False
    encoder_bits: int = field(default=32, metadata=_check(_signal_bits))


@dataclass(frozen=True)
class ImuConfig:
    port: str = "/dev/ttyUSB0"
    baudrate: int = field(default=921_600, metadata=_check(_positive))
    configure: bool = False
    # Axis of the IMU frame that points up in the vehicle (after the sensor's own frame).
    frame: Literal["ENU", "NED", "NWU"] = "ENU"


@dataclass(frozen=True)
class SegmentationConfig:
    """Thresholds that split a run into manoeuvres."""

    stop_speed_m_s: float = field(default=0.05, metadata=_check(_non_negative))
    turn_rate_rad_s: float = field(default=0.15, metadata=_check(_positive))
    accel_m_s2: float = field(default=0.2, metadata=_check(_positive))
    smoothing_s: float = field(default=0.5, metadata=_check(_positive))
    min_segment_s: float = field(default=0.5, metadata=_check(_non_negative))


@dataclass(frozen=True)
class FeaturesConfig:
    """Window lengths and spectral settings of the feature families."""

    window_s: float = field(default=10.0, metadata=_check(_positive))
    hop_s: float = field(default=5.0, metadata=_check(_positive))
    current_window_s: float = field(default=10.0, metadata=_check(_positive))
    welch_segment_s: float = field(default=2.0, metadata=_check(_positive))
    fundamental_band_hz: tuple[float, float] = (5.0, 15.0)
    min_valid_fraction: float = field(default=0.9, metadata=_check(_fraction))
    max_gap_s: float = field(default=0.1, metadata=_check(_positive))
    # Odd harmonics are searched at multiples of the track-pitch excitation (track speed /
    # pitch; a tracked vehicle) or of the in-band fundamental peak (e.g. a wheeled vehicle).
    harmonic_base: Literal["track_pitch", "fundamental"] = "track_pitch"
    # Causal context: also average each feature over the last k windows of the run (0 = off).
    context_windows: int = field(default=0, metadata=_check(_non_negative))
    # Upper edges [Hz] of the bands [0, f] that the IMU statistics (axis std, mean |yaw
    # rate|) and the current shape statistics (std, peaks, crest, skew, kurtosis) are taken
    # in, so that they do not depend on the sample rate (features.band_limit). Unset:
    # STATISTICS_RATE_FRACTION of the nominal rate (VehicleConfig.statistics_hz).
    imu_statistics_hz: float | None = field(default=None, metadata=_check(_positive))
    current_statistics_hz: float | None = field(default=None, metadata=_check(_positive))


# Default statistics band: 0.4 of the nominal Nyquist frequency. A sensor's anti-alias filter
# passes ~0.8 of its Nyquist, so a recording at half the nominal rate still holds the band.
STATISTICS_RATE_FRACTION = 0.2

# A band's cosine term within this fraction of the band edge counts as inside it
# (features.band_limit): a band that close below Nyquist cannot be kept, and is refused.
# 2 B T is an integer or a half for round settings (20 Hz x 10 s, 2.5 Hz x 1.7 s), and a
# measured rate carries the timestamps' resolution (1 us in a candump log: 1e-4 of a 10 ms
# period); without the margin, floor() of an exact integer flips the number of terms.
BAND_EDGE_TOL = 1e-3


@dataclass(frozen=True)
class ClassificationConfig:
    """Settings of the decision stage (the temporal filter over window decisions)."""

    # Mean time the vehicle stays on one terrain [s]. The HMM keeps the terrain over one hop
    # with p_stay = exp(-hop_s / terrain_dwell_s): one prior in seconds whatever the hop.
    terrain_dwell_s: float = field(default=60.0, metadata=_check(_dwell))


ROS_MOTOR_ROLES = ("current_left", "current_right", "speed_left", "speed_right", "voltage")


@dataclass(frozen=True)
class RosConfig:
    """Which topic (and which field) of a ROS 1/2 bag plays which role (``[ros]``).

    Read by ``tracksense.drivers.recording.bags``, whose docstring states the rules. A role
    left empty goes to the single topic of its message type when there is exactly one. The
    unit mapping of each source is stated here, next to the vehicle's drivetrain constants.
    """

    imu: str = ""  # sensor_msgs/Imu topic
    label: str = ""  # std_msgs/String topic of terrain labels (optional)
    # std_msgs/Float32MultiArray (or Float64MultiArray) topic and the order of its values
    motors: str = ""
    motors_fields: str = "current_left,current_right,speed_left,speed_right"
    motors_speed_unit: Literal["m/s", "rad/s"] = "m/s"
    # sensor_msgs/JointState topic; each side is the mean of its joints (by name)
    joint_states: str = ""
    joints_left: list[str] = field(default_factory=list)
    joints_right: list[str] = field(default_factory=list)
    # A per unit of JointState effort: 1 when the driver publishes motor current as effort;
    # for a sprocket torque in N m it is 1 / (k_t * gear_ratio * efficiency).
    effort_to_current_a: float = field(default=1.0, metadata=_check(_positive))
    # JointState velocity is a sprocket (wheel) speed in rad/s, or a surface speed in m/s
    joint_velocity_unit: Literal["rad/s", "m/s"] = "rad/s"
    # nav_msgs/Odometry topic: track speeds from the body twist, v -+ yaw_rate * gauge / 2
    odometry: str = ""
    # role -> "/topic:field.path" (any numeric field, e.g. "/status:left_driver_current");
    # beats the sources above for that role
    fields: dict[str, str] = field(default_factory=dict)
    # role -> unit of that field: A, mA, m/s, rad/s, rpm, rev/s, V (default: the SI unit)
    field_units: dict[str, str] = field(default_factory=dict)
    # "header": the message's header stamp when it has one; "log": the bag's receive time
    time_source: Literal["header", "log"] = "header"

    def configured(self) -> bool:
        return self != RosConfig()


@dataclass(frozen=True)
class VehicleConfig:
    """Everything tracksense knows about one vehicle."""

    vehicle: VehicleBody
    drivetrain: DrivetrainConfig
    tracks: TracksConfig
    suspension: SuspensionConfig
    sensors: SensorsConfig = field(default_factory=SensorsConfig)
    can: CanConfig = field(default_factory=CanConfig)
    imu: ImuConfig = field(default_factory=ImuConfig)
    segmentation: SegmentationConfig = field(default_factory=SegmentationConfig)
    features: FeaturesConfig = field(default_factory=FeaturesConfig)
    classification: ClassificationConfig = field(default_factory=ClassificationConfig)
    # Bag topic map (drivers.recording.bags). ``[ros2]`` is its old form (imu, motors, label,
    # motors_fields, motors_speed_unit), still read when ``[ros]`` is absent.
    ros: RosConfig = field(default_factory=RosConfig)
    ros2: dict[str, str] = field(default_factory=dict)
    source: str = field(default="", compare=False)
    toml_text: str = field(default="", compare=False, repr=False)

    @property
    def name(self) -> str:
        return self.vehicle.name

    @property
    def digest(self) -> str:
        return hashlib.sha256(self.toml_text.encode()).hexdigest()[:16]

    def statistics_hz(self) -> tuple[float, float]:
        """Upper edges [Hz] of the IMU and current statistics bands (``features.
        imu_statistics_hz`` / ``current_statistics_hz``; unset: STATISTICS_RATE_FRACTION of
        the nominal ``sensors`` rate)."""
        f, s = self.features, self.sensors
        imu = f.imu_statistics_hz or STATISTICS_RATE_FRACTION * s.imu_rate_hz
        cur = f.current_statistics_hz or STATISTICS_RATE_FRACTION * s.motor_rate_hz
        return float(imu), float(cur)

    def dbc_path(self) -> Path:
        """The DBC file: a bundled name, or a path relative to the config file."""
        candidate = Path(self.can.dbc)
        if not candidate.is_absolute() and self.source:
            local = Path(self.source).parent / candidate
            if local.exists():
                return regular_file(local, "DBC file", ConfigError)  # a FIFO would block
        if candidate.exists():
            return regular_file(candidate, "DBC file", ConfigError)  # a FIFO would block
        bundled = resources.files("tracksense.drivers") / "dbc" / self.can.dbc
        if bundled.is_file():
            return Path(str(bundled))
        raise ConfigError(f"{self.source or '<config>'}: can.dbc: no DBC file {self.can.dbc!r}")


def bundled_vehicles() -> list[str]:
    """Names of the vehicle configs shipped with tracksense."""
    folder = resources.files("tracksense") / "vehicles"
    return sorted(
        p.name.removesuffix(".toml") for p in folder.iterdir() if p.name.endswith(".toml")
    )


def load_vehicle_config(source: str | Path | None = None) -> VehicleConfig:
    """Load a vehicle config from a TOML path or a bundled name (default: the seed-002 vehicle).

    Raises
    ------
    ConfigError
        One line naming the file and the key: unknown key, missing key, bad type or value.
    """
    if source is None:
        source = DEFAULT_VEHICLE
    path = Path(source)
    if path.suffix != ".toml" and not path.exists():
        bundled = resources.files("tracksense") / "vehicles" / f"{source}.toml"
        if not bundled.is_file():
            names = ", ".join(bundled_vehicles())
            raise ConfigError(f"no vehicle config {str(source)!r} (bundled: {names})")
        text = bundled.read_text(encoding="utf-8")
        where = f"<bundled {source}.toml>"
    else:
        text = _read_config_text(path)
        where = str(path)
    return parse_vehicle_config(text, where)


def _read_config_text(path: Path) -> str:
    """The UTF-8 text of a vehicle file (TOML is UTF-8 by its specification)."""
    regular_file(path, "vehicle config", ConfigError)  # a FIFO would block the read
    try:
        if path.stat().st_size > MAX_CONFIG_BYTES:
            raise ConfigError(
                f"{path}: {path.stat().st_size} bytes is not a vehicle config "
                f"(at most {MAX_CONFIG_BYTES} bytes)"
            )
        return path.read_bytes().decode("utf-8")
    except OSError as err:
        raise ConfigError(f"{path}: cannot read vehicle config: {err.strerror}") from err
    except UnicodeDecodeError as err:
        raise ConfigError(
            f"{path}: not a vehicle config: byte 0x{err.object[err.start]:02x} at offset "
            f"{err.start} is not UTF-8 text"
        ) from err


def parse_vehicle_config(
    text: str, where: str = "<string>", *, implausible: str = "refuse"
) -> VehicleConfig:
    """Parse and validate the TOML text of a vehicle config.

    ``implausible="warn"``: a quantity outside its plausible range (a unit mistake?) is one
    warning line, not an error, for a config that data was already recorded or a model
    trained with (the file it came in still opens; the user is told)."""
    if len(text) > MAX_CONFIG_BYTES:
        raise ConfigError(f"{where}: {len(text)} characters is not a vehicle config")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{where}: not valid TOML: {err}") from err
    except RecursionError as err:  # tomllib recurses into nested arrays and tables
        raise ConfigError(f"{where}: not a vehicle config: nested too deeply") from err
    config = build_dataclass(VehicleConfig, data, where, prefix="", skip={"source", "toml_text"})
    config = dataclasses.replace(config, source=where, toml_text=text)
    try:
        check_vehicle_plausibility(config, where)  # unit mistakes (mm for m, mA for A, ...)
    except ConfigError as err:
        if implausible != "warn":
            raise
        import logging

        logging.getLogger("tracksense.config").warning("%s (taken as written)", err)
    _check_window_lengths(config, where)
    _check_text(config, where)
    _check_fundamental_band(config, where, implausible)
    _check_statistics_bands(config, where)
    _check_ros(config, where)
    for role in config.can.signals:
        if role not in CAN_ROLES:
            raise ConfigError(
                f"{where}: can.signals.{role}: unknown role (known: {', '.join(CAN_ROLES)})"
            )
    return config


def _check_text(config: VehicleConfig, where: str) -> None:
    """The vehicle's name, printed by inspect, the reports and the tables' metadata on one
    line: no control character (a newline, NUL)."""
    if (ch := control_character(config.vehicle.name)) is not None:
        raise ConfigError(f"{where}: vehicle.name: holds the control character {ch}")


def _check_ros(config: VehicleConfig, where: str) -> None:
    """``[ros]``: known roles, fields as "/topic:path"; not both ``[ros]`` and ``[ros2]``."""
    ros = config.ros
    if ros.configured() and config.ros2:
        raise ConfigError(f"{where}: [ros2] is the old name of [ros]: give one of them")
    for table in ("fields", "field_units"):
        for role, value in getattr(ros, table).items():
            if role not in ROS_MOTOR_ROLES:
                known = ", ".join(ROS_MOTOR_ROLES)
                raise ConfigError(f"{where}: ros.{table}.{role}: unknown role (known: {known})")
            if table == "fields" and (":" not in value or not value.startswith("/")):
                raise ConfigError(
                    f"{where}: ros.fields.{role} = {value!r}: expected '/topic:field.path'"
                )


def _check_fundamental_band(config: VehicleConfig, where: str, implausible: str) -> None:
    """``features.fundamental_band_hz``: ordered, and below the nominal IMU Nyquist (as the
    statistics bands: its upper edge too, else the band reads frequencies the IMU never
    sampled). The upper edge is a newer rule: a config data was recorded or a model trained
    with (``implausible="warn"``) is told in one warning and still opens; its spectra stop
    at the measured Nyquist, as before the rule."""
    lo, hi = config.features.fundamental_band_hz
    key = "features.fundamental_band_hz"
    if not 0 <= lo < hi:
        raise ConfigError(f"{where}: {key} = [{lo:g}, {hi:g}]: must be 0 <= low < high [Hz]")
    nyquist = 0.5 * config.sensors.imu_rate_hz
    if lo >= nyquist:
        raise ConfigError(
            f"{where}: {key} = [{lo:g}, {hi:g}]: lies above the IMU Nyquist frequency "
            f"{nyquist:g} Hz (sensors.imu_rate_hz = {config.sensors.imu_rate_hz:g})"
        )
    # the same test as features.band_limit.band_reaches_nyquist, at the nominal rate
    if 2.0 * hi * (1.0 + BAND_EDGE_TOL) >= config.sensors.imu_rate_hz:
        err = ConfigError(
            f"{where}: {key} = [{lo:g}, {hi:g}]: its upper edge must lie below the IMU "
            f"Nyquist frequency {nyquist:g} Hz (sensors.imu_rate_hz = "
            f"{config.sensors.imu_rate_hz:g}) by more than {BAND_EDGE_TOL:.1%}"
        )
        if implausible != "warn":
            raise err
        import logging

        logging.getLogger("tracksense.config").warning(
            "%s (taken as written: its spectra stop at the measured Nyquist)", err
        )


def _check_statistics_bands(config: VehicleConfig, where: str) -> None:
    """``features.imu_statistics_hz`` / ``current_statistics_hz`` below the nominal Nyquist."""
    for key, value, rate_key in (
        ("imu_statistics_hz", config.features.imu_statistics_hz, "imu_rate_hz"),
        ("current_statistics_hz", config.features.current_statistics_hz, "motor_rate_hz"),
    ):
        rate = getattr(config.sensors, rate_key)
        # the same test as features.band_limit.band_reaches_nyquist, at the nominal rate
        if value is not None and 2.0 * value * (1.0 + BAND_EDGE_TOL) >= rate:
            raise ConfigError(
                f"{where}: features.{key} = {value:g}: must lie below the Nyquist frequency "
                f"{0.5 * rate:g} Hz (sensors.{rate_key} = {rate:g}) by more than "
                f"{BAND_EDGE_TOL:.1%}"
            )


def _check_window_lengths(config: VehicleConfig, where: str) -> None:
    """Window lengths and hop [s] between one sample of the slower stream and a week.

    A window (or hop) shorter than one sample period of the slower stream holds at most
    one of its samples; windows closer than that only repeat each other, by the million.
    """
    period = 1.0 / min(config.sensors.imu_rate_hz, config.sensors.motor_rate_hz)
    f = config.features
    for key in ("window_s", "hop_s", "current_window_s", "welch_segment_s"):
        value = getattr(f, key)
        if not period <= value <= MAX_WINDOW_S:
            raise ConfigError(
                f"{where}: features.{key} = {value!r}: must be in [{period:g}, {MAX_WINDOW_S:g}] s "
                "(one sample of the slower stream to a week)"
            )


def build_dataclass(
    cls: type, data: Any, where: str, prefix: str, skip: set[str] = frozenset()
) -> Any:
    """Build dataclass ``cls`` from a TOML table, naming the offending key on any error.

    Reusable for every TOML-described structure of the project (vehicle configs, CSV layouts).
    """
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: {prefix.rstrip('.') or 'top level'}: expected a table")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.name not in skip}
    for key in data:
        if key not in fields:
            known = ", ".join(sorted(fields))
            raise ConfigError(f"{where}: unknown key '{prefix}{key}' (known here: {known})")
    kwargs: dict[str, Any] = {}
    for name, f in fields.items():
        key = f"{prefix}{name}"
        if name not in data:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise ConfigError(f"{where}: missing key '{key}'")
            continue
        value = _coerce(hints[name], data[name], where, key)
        check = f.metadata.get("check")
        if check is not None:
            problem = check(value)
            if problem:
                raise ConfigError(f"{where}: {key} = {data[name]!r}: {problem}")
        kwargs[name] = value
    return cls(**kwargs)


def _coerce(hint: Any, value: Any, where: str, key: str) -> Any:
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if dataclasses.is_dataclass(hint):
        return build_dataclass(hint, value, where, prefix=f"{key}.")
    if origin is Literal:
        if value not in args:
            allowed = ", ".join(repr(a) for a in args)
            raise ConfigError(f"{where}: {key} = {value!r}: must be one of {allowed}")
        return value
    if origin in (types.UnionType, typing.Union):
        if value is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        return _coerce(inner[0], value, where, key)
    if origin is tuple:
        if not isinstance(value, list) or len(value) != len(args):
            raise ConfigError(f"{where}: {key} = {value!r}: expected a list of {len(args)} values")
        return tuple(
            _coerce(a, v, where, f"{key}[{i}]")
            for i, (a, v) in enumerate(zip(args, value, strict=True))
        )
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: {key}: expected a table")
        return {str(k): _coerce(args[1], v, where, f"{key}.{k}") for k, v in value.items()}
    if origin is list:
        if not isinstance(value, list):
            raise ConfigError(f"{where}: {key}: expected a list")
        return [_coerce(args[0], v, where, f"{key}[{i}]") for i, v in enumerate(value)]
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: {key} = {value!r}: expected true or false")
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: {key} = {value!r}: expected an integer")
        if abs(value) > 2**63:  # TOML integers are 64-bit
            raise ConfigError(f"{where}: {key} = {value!r}: out of range")
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{where}: {key} = {value!r}: expected a number")
        if isinstance(value, int) and abs(value) > 2**63:  # TOML integers are 64-bit
            raise ConfigError(f"{where}: {key} = {value!r}: out of range")
        if not math.isfinite(value):
            raise ConfigError(f"{where}: {key} = {value!r}: must be finite")
        return float(value)
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: {key} = {value!r}: expected a string")
        return value
    return value
