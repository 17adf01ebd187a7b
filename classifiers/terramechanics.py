"""Per-terrain physical models for the physics-hypothesis classifier.

Two model structures (physics-hypotheses.md section 3; standard terramechanics, the
equations are reconstructions to be tested, not quotes):

- :class:`RigidSurface` (asphalt, floors): no sinkage, rolling resistance ``f_r W``, thrust
  ``mu W_s (1 - exp(-i / i0))``;
- :class:`BekkerSoil` (gravel, mud, sand, ...): Bekker sinkage and compaction resistance,
  Janosi-Hanamoto thrust ``H(i) = (b L c + W_s tan phi)(1 - K/(i L)(1 - exp(-i L / K)))``.

Both turn with the lateral-resistance moment ``M_r = mu_t W L / 4``, which needs the track
force difference ``F_o - F_i = 2 M_r / B``; the slips this asks of the outer and inner
tracks make the equivalent track ``B_s`` exceed the gauge ``B``.

:func:`forward` predicts, for the measured speed, yaw rate, pitch, roll and longitudinal
specific force of each window, the motion-resistance coefficient ``mu_r``, the mean motor
current, the equivalent track and the level of the first track-pitch harmonic (a power law
in track speed with a turn term, :mod:`~tracksense.classifiers.operating_point`), each with
a model variance blended between straight motion and a pivot turn. Every vehicle constant
comes from the :class:`VehicleConfig`.
Literature parameters (Wong's table, physics-hypotheses.md section 4) are priors only.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from tracksense.classifiers.operating_point import blend_variance, operating_point
from tracksense.config import VehicleConfig

__all__ = [
    "CHANNELS",
    "INPUT_COLUMNS",
    "BekkerSoil",
    "Hypothesis",
    "RigidSurface",
    "compaction_resistance",
    "forward",
    "generic_hypotheses",
    "janosi_hanamoto_thrust",
    "literature_hypotheses",
    "rigid_thrust",
    "sinkage",
    "sprocket_speed",
    "traversability",
]

G = 9.80665  # standard gravity [m/s^2]
# Feature-table columns the models predict, and the inputs they take.
CHANNELS = ("mu_r", "current_mean", "equivalent_track", "acc_h1_db")
INPUT_COLUMNS = ("speed_mean", "yaw_rate_abs_mean", "pitch_mean", "roll_mean", "acc_x_mean")
# Slip ceiling: a track asked for more than its maximum thrust spins at this slip.
MAX_SLIP = 0.95
_BISECTION_STEPS = 40


@dataclass(frozen=True)
class RigidSurface:
    """Rigid ground: rolling resistance f_r, thrust mu W_s (1 - exp(-i/i0)), lateral mu_t.

    ``f_int`` is the running gear's internal resistance (track flexing, idlers, sprocket)
    per unit normal load [-]: the motors pay it, but the ground does not, so it costs
    current without asking the track for slip (Wong, internal resistance of tracks).
    """

    name: str
    terrain: str
    f_r: float = 0.013
    mu: float = 0.85
    i0: float = 0.05
    mu_t: float = 0.5
    f_int: float = 0.1
    vib_db: float = 0.0  # 1st track-pitch harmonic in straight motion at V_REF [dB]
    vib_exponent: float = 2.0  # PSD ~ v_track^n: dB per dB of track speed [-]
    vib_turn: float = 0.0  # change of that level in a pivot turn [dB]
    current_offset: float = 0.0  # drivetrain current not explained by the config [A]
    sigma: tuple[float, float, float, float] = (0.05, 1.5, 0.05, 3.0)  # per CHANNELS
    # Model spread of each channel in a pivot turn (None: as in straight motion); the
    # variance is blended by the turn share tau (operating_point.blend_variance).
    sigma_turn: tuple[float, float, float, float] | None = None
    kind: str = field(default="rigid", init=False)

    # Parameters a calibration may move, with their prior spread (log-space for positive).
    free = ("f_r", "mu", "i0", "mu_t", "f_int")


@dataclass(frozen=True)
class BekkerSoil:
    """Deformable soil: Bekker (n, k_c, k_phi) and Mohr-Coulomb / Janosi-Hanamoto (c, phi, K).

    Units as in Wong's table: k_c kN/m^(n+1), k_phi kN/m^(n+2), c kPa, phi deg, K m.
    ``f_int``: internal resistance of the running gear per unit load [-], as on
    :class:`RigidSurface`.
    """

    name: str
    terrain: str
    n: float = 1.0
    k_c: float = 1.0
    k_phi: float = 600.0
    c: float = 1.0
    phi_deg: float = 30.0
    K: float = 0.01
    mu_t: float = 0.5
    f_int: float = 0.1
    vib_db: float = 0.0
    vib_exponent: float = 2.0
    vib_turn: float = 0.0
    current_offset: float = 0.0
    sigma: tuple[float, float, float, float] = (0.05, 1.5, 0.05, 3.0)
    sigma_turn: tuple[float, float, float, float] | None = None
    kind: str = field(default="soil", init=False)

    free = ("k_phi", "c", "phi_deg", "K", "mu_t", "f_int")


Hypothesis = RigidSurface | BekkerSoil


def literature_hypotheses() -> list[Hypothesis]:
    """The default bank: Wong's soils and the seed-002 vibration levels as priors."""
    # Vibration intercepts: 1st track-pitch harmonic of Galati & Reina 2019 table 4 [dB].
    return [
        RigidSurface("asphalt", "asphalt", vib_db=10.67),
        BekkerSoil(
            "gravel",
            "gravel",
            n=1.0,
            k_c=1.0,
            k_phi=600.0,
            c=1.0,
            phi_deg=40.0,
            K=0.01,
            mu_t=0.6,
            vib_db=1.797,
        ),
        BekkerSoil(
            "mud/clayey_soil",
            "mud",
            n=0.7,
            k_c=16.03,
            k_phi=1262.0,
            c=2.07,
            phi_deg=10.0,
            K=0.006,
            mu_t=0.4,
            vib_db=-6.794,
        ),
        BekkerSoil(
            "mud/lean_clay",
            "mud",
            n=0.15,
            k_c=1.52,
            k_phi=119.6,
            c=13.79,
            phi_deg=11.0,
            K=0.006,
            mu_t=0.4,
            vib_db=-6.794,
        ),
        BekkerSoil(
            "mud/heavy_clay",
            "mud",
            n=0.11,
            k_c=1.84,
            k_phi=103.0,
            c=20.69,
            phi_deg=6.0,
            K=0.006,
            mu_t=0.4,
            vib_db=-6.794,
        ),
        BekkerSoil(
            "sand/dry_sand",
            "sand",
            n=1.1,
            k_c=0.99,
            k_phi=1528.0,
            c=1.04,
            phi_deg=28.0,
            K=0.025,
            mu_t=0.5,
            vib_db=10.37,
        ),
        BekkerSoil(
            "sand/lete_sand",
            "sand",
            n=0.79,
            k_c=102.0,
            k_phi=5301.0,
            c=1.3,
            phi_deg=31.1,
            K=0.025,
            mu_t=0.5,
            vib_db=10.37,
        ),
        BekkerSoil(
            "sandy_loam",
            "sandy_loam",
            n=0.7,
            k_c=5.27,
            k_phi=1515.0,
            c=1.72,
            phi_deg=29.0,
            K=0.01,
            mu_t=0.5,
        ),
        BekkerSoil(
            "snow", "snow", n=1.6, k_c=4.37, k_phi=196.7, c=1.03, phi_deg=19.7, K=0.05, mu_t=0.3
        ),
    ]


def generic_hypotheses(terrain: str) -> list[Hypothesis]:
    """Broad priors for a label with no literature model: one rigid, one soil (calibrated)."""
    return [
        RigidSurface(f"{terrain}/generic_rigid", terrain, f_r=0.03, mu=0.6),
        BekkerSoil(
            f"{terrain}/generic_soil",
            terrain,
            n=0.8,
            k_c=10.0,
            k_phi=1000.0,
            c=2.0,
            phi_deg=25.0,
            K=0.015,
        ),
    ]


def sinkage(p: Any, *, b: float, n: float, k_c: float, k_phi: float) -> Any:
    """Bekker sinkage z = (p / (k_c/b + k_phi))^(1/n) [m]; p [Pa], k_c, k_phi in kN units."""
    k = (k_c / b + k_phi) * 1e3
    return (np.asarray(p) / k) ** (1.0 / n)


def compaction_resistance(
    W_s: Any, *, b: float, L: float, n: float, k_c: float, k_phi: float
) -> Any:
    """Compaction resistance of one track R_c = b (k_c/b + k_phi) z^(n+1) / (n+1) [N]."""
    z = sinkage(np.asarray(W_s) / (b * L), b=b, n=n, k_c=k_c, k_phi=k_phi)
    return b * (k_c / b + k_phi) * 1e3 * z ** (n + 1.0) / (n + 1.0)


def janosi_hanamoto_thrust(
    i: Any, *, W_s: Any, b: float, L: float, c: float, phi_deg: float, K: float
) -> Any:
    """Thrust of one track H(i) = (b L c + W_s tan phi)(1 - K/(iL)(1 - e^(-iL/K))) [N]."""
    i = np.maximum(np.asarray(i, dtype=float), 1e-9)
    h_max = b * L * c * 1e3 + np.asarray(W_s) * np.tan(np.radians(phi_deg))
    return h_max * (1.0 - K / (i * L) * (1.0 - np.exp(-i * L / K)))


def rigid_thrust(i: Any, *, W_s: Any, mu: float, i0: float) -> Any:
    """Thrust of one track on a rigid surface mu W_s (1 - exp(-i/i0)) [N]."""
    return mu * np.asarray(W_s) * (1.0 - np.exp(-np.asarray(i, dtype=float) / i0))


def _thrust(h: Hypothesis, i: Any, W_s: Any, vehicle: VehicleConfig) -> Any:
    if isinstance(h, RigidSurface):
        return rigid_thrust(i, W_s=W_s, mu=h.mu, i0=h.i0)
    return janosi_hanamoto_thrust(
        i,
        W_s=W_s,
        b=vehicle.tracks.width_m,
        L=vehicle.tracks.contact_length_m,
        c=h.c,
        phi_deg=h.phi_deg,
        K=h.K,
    )


def _slip_for(h: Hypothesis, F: np.ndarray, W_s: np.ndarray, vehicle: VehicleConfig) -> np.ndarray:
    """Slip magnitude at which one track delivers |F| (bisection; thrust is monotone in i)."""
    target = np.abs(F)
    lo = np.zeros_like(target)
    hi = np.full_like(target, MAX_SLIP)
    for _ in range(_BISECTION_STEPS):
        mid = 0.5 * (lo + hi)
        short = _thrust(h, mid, W_s, vehicle) < target
        lo = np.where(short, mid, lo)
        hi = np.where(short, hi, mid)
    return 0.5 * (lo + hi)


def sprocket_speed(u: Any, F: Any, slip: Any) -> Any:
    """Track (sprocket) speed of a track with ground speed ``u`` [m/s] delivering force ``F``.

    Slip is relative to the track's own direction of travel (Wong): a track whose force
    points along its motion drives, ``i = 1 - u/s`` so ``s = u / (1 - i)`` (the track runs
    faster than the ground); one whose force opposes its motion brakes, skid
    ``i = 1 - s/u`` so ``s = u (1 - i)``. In a pivot turn the inner track moves backwards
    and pushes backwards: it drives, and spins faster than the ground like the outer one.
    """
    u = np.asarray(u, dtype=float)
    drives = np.asarray(F) * u >= 0.0
    slip = np.asarray(slip, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(drives, u / (1.0 - slip), u * (1.0 - slip))


def resistance_coefficient(h: Hypothesis, W_n: Any, vehicle: VehicleConfig) -> Any:
    """External (ground) motion resistance per unit normal load, both tracks [-].

    Rolling resistance on a rigid surface, Bekker compaction resistance on soil; the
    running gear's internal resistance ``f_int`` is not included.
    """
    if isinstance(h, RigidSurface):
        return np.full_like(np.asarray(W_n, dtype=float), h.f_r)
    W_s = np.asarray(W_n) / 2.0
    R_c = compaction_resistance(
        W_s,
        b=vehicle.tracks.width_m,
        L=vehicle.tracks.contact_length_m,
        n=h.n,
        k_c=h.k_c,
        k_phi=h.k_phi,
    )
    return 2.0 * R_c / np.asarray(W_n)


def forward(
    h: Hypothesis, inputs: dict[str, np.ndarray], vehicle: VehicleConfig
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Predicted mean and model variance of each channel in :data:`CHANNELS`.

    Parameters
    ----------
    h : Hypothesis
    inputs : dict of arrays
        ``speed_mean`` [m/s], ``yaw_rate_abs_mean`` [rad/s], ``pitch_mean``, ``roll_mean``
        [rad], ``acc_x_mean`` (longitudinal specific force ``a_x + g sin(pitch)``, as the
        accelerometer measures it) [m/s^2]. A NaN input makes that window's predictions NaN.
    vehicle : VehicleConfig

    Returns
    -------
    dict channel -> (mean, variance); ``equivalent_track`` is NaN without a turn.
    """
    m = vehicle.vehicle.mass_kg
    B = vehicle.vehicle.gauge_m
    L = vehicle.tracks.contact_length_m
    d = vehicle.drivetrain
    V = np.asarray(inputs["speed_mean"], dtype=float)
    w = np.abs(np.asarray(inputs["yaw_rate_abs_mean"], dtype=float))
    pitch = np.asarray(inputs["pitch_mean"], dtype=float)
    roll = np.asarray(inputs["roll_mean"], dtype=float)
    f_x = np.asarray(inputs["acc_x_mean"], dtype=float)
    W_n = m * G * np.cos(pitch) * np.cos(roll)  # normal load on both tracks [N]
    rho = resistance_coefficient(h, W_n, vehicle)
    # acc_x_mean is the accelerometer's specific force f_x = a_x + g sin(pitch): it already
    # carries the grade, which must not be added a second time.
    F = W_n * rho + m * f_x  # ground force, straight line [N]
    dF = 2.0 * (h.mu_t * W_n * L / 4.0) / B  # F_o - F_i = 2 M_r / B
    turning = w > vehicle.segmentation.turn_rate_rad_s
    F_o = F / 2.0 + np.where(turning, dF / 2.0, 0.0)  # ground force per track [N]
    F_i = F / 2.0 - np.where(turning, dF / 2.0, 0.0)
    u_o = V + w * B / 2.0  # ground speed of each track [m/s]
    u_i = V - w * B / 2.0
    # The sprocket also pays the internal resistance, against each track's own motion.
    internal = h.f_int * W_n / 2.0
    S_o = F_o + internal * np.sign(u_o)
    S_i = F_i + internal * np.sign(u_i)
    # Motor current per side: I = I_0 + F r / (eta N k_t); the mean of both sides.
    amps_per_newton = d.sprocket_radius_m / (
        d.efficiency * d.gear_ratio * d.torque_constant_nm_per_a
    )
    current = (
        d.no_load_current_a + h.current_offset + amps_per_newton * 0.5 * (np.abs(S_o) + np.abs(S_i))
    )
    # Equivalent track B_s = (s_o - s_i) / w_z, the sprocket-speed difference per yaw rate,
    # at the reference condition of the turn model: a steady pivot on level ground (M_r =
    # mu_t W L / 4 is Wong's pivot-turn moment). The EKF that measures B_s fits one
    # constant per turn and skid-steer ICR studies find it insensitive to turn radius, so
    # the grade and acceleration of the window (noisy in a turn, and read by the current
    # channel) are not propagated into it. Ground forces only: internal resistance makes
    # no slip.
    W_s = W_n / 2.0
    F_ref = W_n * rho / 2.0  # level-ground rolling share per track [N]
    u_ref = w * B / 2.0  # pivot: tracks at +/- w B / 2 over the ground [m/s]
    F_ro, F_ri = F_ref + dF / 2.0, F_ref - dF / 2.0
    s_o = sprocket_speed(u_ref, F_ro, _slip_for(h, F_ro, W_s, vehicle))
    s_i = sprocket_speed(-u_ref, F_ri, _slip_for(h, F_ri, W_s, vehicle))
    with np.errstate(divide="ignore", invalid="ignore"):
        B_s = np.where(turning, (s_o - s_i) / w, np.nan)
    # Vibration: power law in the tracks' mean ground speed, shifted by the skid of a turn
    # (operating_point explains both regressors).
    s_speed, tau = operating_point(inputs, vehicle)
    bad = ~(
        np.isfinite(V) & np.isfinite(w) & np.isfinite(pitch) & np.isfinite(roll) & np.isfinite(f_x)
    )
    out = {
        "mu_r": rho + h.f_int,  # what the currents measure: ground plus internal
        "current_mean": current,
        "equivalent_track": B_s,
        "acc_h1_db": h.vib_db + h.vib_exponent * s_speed + h.vib_turn * tau,
    }
    sig_turn = h.sigma if h.sigma_turn is None else h.sigma_turn
    result = {}
    for k, (name, mean) in enumerate(out.items()):
        mean = np.where(bad, np.nan, np.asarray(mean, dtype=float))
        var = blend_variance(h.sigma[k] ** 2, sig_turn[k] ** 2, tau)
        result[name] = (mean, np.where(np.isfinite(var), var, h.sigma[k] ** 2))
    return result


def traversability(
    h: Hypothesis, inputs: dict[str, np.ndarray], vehicle: VehicleConfig
) -> np.ndarray:
    """Drawbar-pull margin DP/W = (max thrust - resistance) / W - grade, per window [-]."""
    m = vehicle.vehicle.mass_kg
    pitch = np.asarray(inputs["pitch_mean"], dtype=float)
    roll = np.asarray(inputs["roll_mean"], dtype=float)
    W = m * G
    W_n = W * np.cos(pitch) * np.cos(roll)
    rho = resistance_coefficient(h, W_n, vehicle)
    if isinstance(h, RigidSurface):
        h_max = h.mu * W_n
    else:
        A = 2.0 * vehicle.tracks.width_m * vehicle.tracks.contact_length_m
        h_max = A * h.c * 1e3 + W_n * np.tan(np.radians(h.phi_deg))
    return (h_max - rho * W_n) / W - np.sin(pitch)


def with_params(h: Hypothesis, **values: float) -> Hypothesis:
    """A copy of ``h`` with some parameters replaced."""
    return dataclasses.replace(h, **values)
