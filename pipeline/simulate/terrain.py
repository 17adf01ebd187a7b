"""Terrain models of the simulator: terramechanics, lateral resistance, road roughness.

Each terrain is a :class:`TerrainModel`: Bekker pressure-sinkage and Janosi-Hanamoto
shear parameters for deformable soils (Wong's table as quoted in
``physics-hypotheses.md`` section 4, adjusted within plausible ranges), a rigid-surface model
for asphalt, a lateral-resistance coefficient for skid steering, an ISO 8608 roughness
class and the pad-terrain contact mode that shapes the vertical vibration.

These are properties of the *world*, not of the vehicle, so they live here and not in the
vehicle config. The values are simulator priors, calibrated so that the seed-002 vehicle
reproduces Tables 1, 2 and 4 of Galati & Reina 2019; they are not measured soil data.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from tracksense.errors import ConfigError

__all__ = [
    "ISO8608_GD0",
    "TERRAINS",
    "TERRAIN_NAMES",
    "TerrainModel",
    "compaction_resistance",
    "get_terrain",
    "iso8608_profile",
    "lateral_resistance_moment",
    "max_thrust",
    "motion_resistance",
    "sinkage",
    "skid_thrust",
    "slip_for_thrust",
    "thrust",
]

F64 = NDArray[np.float64]

G = 9.80665  # m/s^2 standard gravity (a constant of nature, not of the vehicle)

# ISO 8608 class geometric-mean displacement PSD at n0 = 0.1 cycle/m [m^3], waviness w = 2.
ISO8608_GD0 = {"A": 16e-6, "B": 64e-6, "C": 256e-6, "D": 1024e-6, "E": 4096e-6}
ISO8608_N0 = 0.1  # cycle/m reference spatial frequency


@dataclass(frozen=True)
class TerrainModel:
    """Physical parameters of one terrain class (SI units unless stated).

    Bekker/Janosi-Hanamoto: ``n`` [-], ``k_c`` [N/m^(n+1)], ``k_phi`` [N/m^(n+2)],
    ``cohesion`` [Pa], ``phi_deg`` friction angle [deg], ``shear_k`` shear modulus K [m].
    Rigid surface (``rigid=True``): thrust ``mu_peak W (1 - exp(-i / i0))``, no sinkage.
    ``rolling_coeff``: surface rolling/hysteresis and grouser-soil shearing resistance
    that the compaction term does not capture (Wong's empirical motion-resistance
    coefficient less the compaction part), fraction of the normal load.
    ``mu_t``: lateral resistance coefficient of skid steering (M_r = mu_t W L / 4).
    ``contact_hz``/``contact_damping``: hull bounce mode on this terrain (suspension in
    series with the pad-terrain contact stiffness, damped by the soil); it shapes both the
    roughness response and the track-pitch excitation near the fundamental.
    ``chordal_accel``: free-hull acceleration amplitudes [m/s^2] of the track-pitch
    (chordal + sprocket-engagement) excitation at harmonics 1, 3, 5, 7 of v / pitch, at
    0.75 m/s and nominal tension: how strongly the terrain supports the pad joints (rigid
    ground: full chordal dip) and how much it damps the engagement impacts.
    ``moisture``: (low, high) range of the per-run moisture index in [0, 1]; its effect on
    resistance and lateral friction is ``moisture_resistance`` and ``moisture_mu_t``
    (relative change per unit of moisture about the mid-range); ``moisture_vibration_db``
    the change of the vibration level [dB per unit of moisture] (wet soil damps it).
    ``patch_std``/``patch_length_m``: relative spatial variation of resistance within a
    run (terrain patchiness) and its correlation length.
    ``impulse_rate_hz``/``impulse_n``: load impacts from stones (gravel), rate at 0.75 m/s
    and amplitude [N] per track.
    """

    name: str
    rigid: bool
    n: float = 1.0
    k_c: float = 0.0
    k_phi: float = 1.0e9
    cohesion: float = 0.0
    phi_deg: float = 30.0
    shear_k: float = 0.01
    mu_peak: float = 0.8
    i0: float = 0.1
    rolling_coeff: float = 0.03
    mu_t: float = 0.5
    iso_class: str = "A"
    contact_hz: float = 12.0
    contact_damping: float = 0.2
    chordal_accel: tuple[float, float, float, float] = (1.0, 0.5, 0.3, 0.2)
    moisture: tuple[float, float] = (0.0, 0.2)
    moisture_resistance: float = 0.0
    moisture_mu_t: float = 0.0
    moisture_vibration_db: float = 0.0
    patch_std: float = 0.03
    patch_length_m: float = 3.0
    impulse_rate_hz: float = 0.0
    impulse_n: float = 0.0


# Simulator priors, calibrated so that the seed-002 vehicle reproduces Galati & Reina 2019
# Tables 1, 2, 4 (checked by tests/pipeline/test_sim_physics.py). Bekker/J-H values start from
# Wong's table (physics-hypotheses.md section 4); shear moduli K are effective values that
# also absorb the belt's lateral-longitudinal shear coupling, so they exceed Wong's.
TERRAINS: dict[str, TerrainModel] = {
    # rigid: exponential thrust-slip of rubber pads, no sinkage; ISO class A road
    "asphalt": TerrainModel(
        name="asphalt",
        rigid=True,
        mu_peak=0.85,
        i0=0.224,
        rolling_coeff=0.030,
        mu_t=0.7,
        iso_class="A",
        contact_hz=10.3,
        contact_damping=0.35,
        chordal_accel=(2.04, 0.70, 0.69, 0.53),
        moisture=(0.0, 0.3),
        moisture_resistance=0.0,
        moisture_mu_t=-0.15,
        patch_std=0.03,
        patch_length_m=5.0,
    ),
    # firm frictional soil (no Bekker entry): large k_phi, little cohesion; stone impacts
    "gravel": TerrainModel(
        name="gravel",
        rigid=False,
        n=0.8,
        k_c=5.0e3,
        k_phi=4.0e6,
        cohesion=200.0,
        phi_deg=34.0,
        shear_k=0.062,
        rolling_coeff=0.046,
        mu_t=0.9,
        iso_class="C",
        contact_hz=13.0,
        contact_damping=0.3,
        chordal_accel=(1.07, 0.305, 0.215, 0.178),
        moisture=(0.0, 0.4),
        moisture_resistance=0.1,
        moisture_mu_t=-0.1,
        patch_std=0.06,
        patch_length_m=2.0,
        impulse_rate_hz=6.0,
        impulse_n=25.0,
    ),
    # Wong's clayey soil (55 % moisture) with a weaker wet top layer; soft, damped contact
    "mud": TerrainModel(
        name="mud",
        rigid=False,
        n=0.7,
        k_c=16.03e3,
        k_phi=1262e3,
        cohesion=1500.0,
        phi_deg=10.0,
        shear_k=0.061,
        rolling_coeff=0.19,
        mu_t=0.85,
        iso_class="B",
        contact_hz=7.3,
        contact_damping=0.09,
        chordal_accel=(0.05, 0.098, 0.068, 0.056),
        moisture=(0.1, 1.0),
        moisture_resistance=1.2,
        moisture_mu_t=0.3,
        moisture_vibration_db=-25.0,
        patch_std=0.12,
        patch_length_m=1.5,
    ),
    # Wong's dry sand (n, k_c, k_phi); sand fills the pad joints: weak chordal fundamental
    "sand": TerrainModel(
        name="sand",
        rigid=False,
        n=1.1,
        k_c=0.99e3,
        k_phi=1528e3,
        cohesion=500.0,
        phi_deg=33.0,
        shear_k=0.030,
        rolling_coeff=0.33,
        mu_t=0.65,
        iso_class="D",
        contact_hz=10.7,
        contact_damping=0.06,
        chordal_accel=(0.02, 1.05, 0.84, 0.77),
        moisture=(0.0, 0.6),
        moisture_resistance=-0.5,
        moisture_mu_t=-0.1,
        patch_std=0.05,
        patch_length_m=3.0,
    ),
}

# the simulator's terrains, in campaign order (run seeds derive from the position)
TERRAIN_NAMES: tuple[str, ...] = tuple(TERRAINS)


def get_terrain(name: str) -> TerrainModel:
    """The terrain model called ``name``; one-line error for an unknown name."""
    try:
        return TERRAINS[name]
    except KeyError as err:
        known = ", ".join(sorted(TERRAINS))
        raise ConfigError(f"unknown terrain {name!r} (known: {known})") from err


def sinkage(load_n: F64 | float, terrain: TerrainModel, *, width_m: float, length_m: float) -> F64:
    """Static sinkage of one track, Bekker: z = (p / (k_c/b + k_phi))^(1/n) [m]."""
    if terrain.rigid:
        return np.zeros_like(np.asarray(load_n, dtype=float))
    p = np.asarray(load_n, dtype=float) / (width_m * length_m)  # mean ground pressure [Pa]
    k = terrain.k_c / width_m + terrain.k_phi
    return (np.maximum(p, 0.0) / k) ** (1.0 / terrain.n)


def compaction_resistance(
    load_n: F64 | float, terrain: TerrainModel, *, width_m: float, length_m: float
) -> F64:
    """Bekker compaction resistance of one track [N].

    R_c = (W_s / L)^((n+1)/n) / ((n+1) (k_c + b k_phi)^(1/n)); zero on a rigid surface.
    """
    w = np.maximum(np.asarray(load_n, dtype=float), 0.0)
    if terrain.rigid:
        return np.zeros_like(w)
    n = terrain.n
    k = terrain.k_c + width_m * terrain.k_phi
    return (w / length_m) ** ((n + 1.0) / n) / ((n + 1.0) * k ** (1.0 / n))


def motion_resistance(
    load_n: F64 | float, terrain: TerrainModel, *, width_m: float, length_m: float
) -> F64:
    """External motion resistance of one track [N]: compaction + surface rolling term."""
    w = np.maximum(np.asarray(load_n, dtype=float), 0.0)
    rc = compaction_resistance(w, terrain, width_m=width_m, length_m=length_m)
    return rc + terrain.rolling_coeff * w


def max_thrust(
    load_n: F64 | float, terrain: TerrainModel, *, width_m: float, length_m: float
) -> F64:
    """Maximum tractive effort of one track [N]: A c + W tan(phi), or mu W on rigid ground."""
    w = np.maximum(np.asarray(load_n, dtype=float), 0.0)
    if terrain.rigid:
        return terrain.mu_peak * w
    return width_m * length_m * terrain.cohesion + w * np.tan(np.radians(terrain.phi_deg))


def thrust(
    slip: F64 | float,
    load_n: F64 | float,
    terrain: TerrainModel,
    *,
    width_m: float,
    length_m: float,
) -> F64:
    """Thrust of one track at slip ``i`` in [0, 1) [N].

    Soil (Janosi-Hanamoto): H = F_max (1 - K/(i L) (1 - exp(-i L / K))).
    Rigid: H = mu W (1 - exp(-i / i0)).
    """
    i = np.maximum(np.asarray(slip, dtype=float), 1e-9)
    fmax = max_thrust(load_n, terrain, width_m=width_m, length_m=length_m)
    if terrain.rigid:
        return fmax * (1.0 - np.exp(-i / terrain.i0))
    a = i * length_m / terrain.shear_k
    return fmax * (1.0 - (1.0 - np.exp(-a)) / a)


def skid_thrust(
    slip: F64 | float,
    load_n: F64 | float,
    terrain: TerrainModel,
    *,
    width_m: float,
    length_m: float,
    track_speed: F64 | float,
    lateral_speed: F64 | float,
    v_min: float = 0.05,
) -> F64:
    """Longitudinal thrust of a track that also slides sideways (skid steering) [N].

    The shear stress acts against the resultant slip velocity (Wong's skid-steering
    theory), so only its longitudinal share pushes: F = H(i) dv / sqrt(dv^2 + v_lat^2),
    with dv = i |V| / (1 - i) the longitudinal slip velocity and v_lat = |w_z| L / 4 the
    mean lateral sliding speed. In a turn this is why the tracks need more slip, and the
    equivalent track B_s grows, on terrain with a soft shear law.
    """
    i = np.asarray(slip, dtype=float)
    h = thrust(i, load_n, terrain, width_m=width_m, length_m=length_m)
    dv = i * np.maximum(np.abs(track_speed), v_min) / (1.0 - np.minimum(i, 0.99))
    return h * dv / np.sqrt(dv * dv + np.asarray(lateral_speed) ** 2 + 1e-6)


def slip_for_thrust(
    force_n: F64,
    load_n: F64 | float,
    terrain: TerrainModel,
    *,
    width_m: float,
    length_m: float,
    track_speed: F64 | float = 1.0,
    lateral_speed: F64 | float = 0.0,
    v_min: float = 0.05,
    max_slip: float = 0.95,
) -> F64:
    """Slip magnitude |i| at which :func:`skid_thrust` equals |F|, in [0, ``max_slip``].

    Vectorised bisection (the thrust is monotone in slip); a force beyond the thrust at
    ``max_slip`` saturates there (the track digs in / spins).
    """
    target = np.abs(np.asarray(force_n, dtype=float))
    lo = np.zeros_like(target)
    hi = np.full_like(target, max_slip)
    kw = {
        "width_m": width_m,
        "length_m": length_m,
        "track_speed": track_speed,
        "lateral_speed": lateral_speed,
        "v_min": v_min,
    }
    for _ in range(30):  # 0.95 / 2^30: far below any slip that matters
        mid = 0.5 * (lo + hi)
        low = skid_thrust(mid, load_n, terrain, **kw) < target
        lo = np.where(low, mid, lo)
        hi = np.where(low, hi, mid)
    return 0.5 * (lo + hi)


def lateral_resistance_moment(weight_n: F64 | float, mu_t: F64 | float, *, length_m: float) -> F64:
    """Moment of lateral resistance of skid steering, M_r = mu_t W L / 4 [N m]."""
    return np.asarray(mu_t, dtype=float) * np.asarray(weight_n, dtype=float) * length_m / 4.0


def iso8608_profile(
    distance_m: F64,
    iso_class: str,
    rng: np.random.Generator,
    *,
    envelope_m: float = 0.0,
    dx_m: float = 0.005,
) -> F64:
    """Road elevation [m] at the travelled distances, ISO 8608 class ``iso_class``.

    Spectral synthesis on a uniform spatial grid: white noise shaped in the frequency domain
    by sqrt(G_d(n)), G_d(n) = G_d(n0) (n / n0)^-2, then sampled at ``distance_m`` by linear
    interpolation. Speed converts it to time: a temporal PSD G_d(f/v)/v. ``envelope_m``
    is the bridging length of the track: wavelengths shorter than it are enveloped by the
    tensioned belt (first-order spatial low-pass at n = 1 / envelope_m).
    """
    if iso_class not in ISO8608_GD0:
        raise ConfigError(f"unknown ISO 8608 class {iso_class!r} (known: A..E)")
    d = np.asarray(distance_m, dtype=float)
    length = float(np.max(d) - np.min(d)) if d.size else 0.0
    m = max(int(np.ceil(length / dx_m)) + 2, 16)
    m += m % 2
    n_sp = np.fft.rfftfreq(m, d=dx_m)  # cycle/m
    gd = np.zeros_like(n_sp)
    nz = n_sp > 0.01  # the 0.01 cycle/m floor keeps the 1/n^2 law finite
    gd[nz] = ISO8608_GD0[iso_class] * (n_sp[nz] / ISO8608_N0) ** -2.0
    # one-sided PSD G_d -> Fourier amplitudes of unit-variance white noise: |X| = sqrt(G m / 2dx)
    if envelope_m > 0:
        gd = gd / (1.0 + (n_sp * envelope_m) ** 2)
    spec = np.fft.rfft(rng.standard_normal(m)) * np.sqrt(gd / (2.0 * dx_m))
    z = np.fft.irfft(spec, n=m)
    grid = np.min(d, initial=0.0) + dx_m * np.arange(m)
    return np.interp(d, grid, z)
