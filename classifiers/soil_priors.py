"""Literature priors of the physics-hypothesis bank (physics-hypotheses.md section 4).

The default bank of :class:`~tracksense.classifiers.terramechanics.Hypothesis` objects, one
per distinct soil or rigid surface, with the literature values a fit starts from and the
per-terrain ranges it stays inside (:func:`literature_hypotheses`), and the broad priors of a
label the literature has no model for (:func:`generic_hypotheses`). The forward models these
parameters feed are in terramechanics.py.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from tracksense.classifiers.terramechanics import NO_HARMONICS_DB, Hypothesis, with_params

__all__ = [
    "SEED002_EQUIVALENT_TRACK",
    "SEED002_TURN",
    "generic_hypotheses",
    "literature_hypotheses",
]

_VIB_FIELDS = ("vib_db", "vib_fc", "vib_harmonics_db")
# Seed 002 table 1: equivalent track [m] of its vehicle in the paper's turn (on the spot,
# 45 deg/s: speed [m/s], yaw rate [rad/s]); table 4: harmonics 3, 5, 7 over the 1st [dB].
SEED002_EQUIVALENT_TRACK = {"sand": 1.269, "gravel": 1.252, "mud": 1.329, "asphalt": 1.159}
SEED002_TURN = (0.0, 0.7853981633974483)
_TABLE4 = {
    "sand": (10.37, 2.637, -0.108, -1.179),
    "gravel": (1.797, -7.605, -11.63, -13.68),
    "mud": (-6.794, -18.29, -21.78, -23.61),
    "asphalt": (10.67, -0.778, -1.494, -4.079),
}


def _harmonics(terrain: str) -> tuple[float, float, float]:
    first, *higher = _TABLE4[terrain]
    return tuple(round(v - first, 2) for v in higher)  # type: ignore[return-value]


def _rigid(name: str, terrain: str, source: str, **kw: Any) -> Hypothesis:
    vib = {k: kw.pop(k) for k in _VIB_FIELDS if k in kw}
    ranges = kw.pop("ranges", {})
    return Hypothesis(name, terrain, "rigid", dict(kw), ranges=ranges, source=source, **vib)


def _soil(name: str, terrain: str, source: str, **kw: Any) -> Hypothesis:
    vib = {k: kw.pop(k) for k in _VIB_FIELDS if k in kw}
    ranges = kw.pop("ranges", {})
    return Hypothesis(name, terrain, "soil", dict(kw), ranges=ranges, source=source, **vib)


def literature_hypotheses(kind: str = "tracked") -> list[Hypothesis]:
    """The default bank, one hypothesis per distinct soil, literature values as priors.

    Bekker and shear values: Wong's table (physics-hypotheses.md section 4). ``f_s``: the
    motion resistance beyond compaction of seed 002's vehicle, from its table 2 currents
    through its drivetrain: the excess over asphalt (sand +0.29, mud +0.16, gravel +0.03
    per unit weight) on top of asphalt's own rolling resistance ``f_r``, which the asphalt
    current also paid (compaction: < 0.002 at 40 kg). Turning: seed 002 table 1's
    equivalent track of its vehicle in the paper's turn, :data:`SEED002_EQUIVALENT_TRACK`,
    updates Wong's shear (``K``, ``c``, ``phi``) or the rubber's thrust-slip ``i0`` and the
    lateral resistance ``mu_t``: the bounded MAP of those parameters (prior at Wong's
    value, sd a quarter of the range, table 1 with sd 0.02 m) through this module's forward
    model (least_squares at the paper's pivot, ``SEED002_TURN``; tests/classifiers/
    test_physics.py checks the bank reproduces tables 1 and 2). The slip a skid turn needs
    is what table 1 measures; Wong's shear-test values (K 0.6-2.5 cm) gave 1.07-1.16 m
    where the rubber tracks measured 1.16-1.33 m. Vibration: seed 002 table 4, first harmonic
    [dB] and the 3rd, 5th, 7th over it (a track's links; "wheeled": the first line only).
    ``kind``: "tracked" rubber tracks (f_r 0.03 on asphalt) or "wheeled" tyres (0.015).
    """
    f_r = 0.015 if kind == "wheeled" else 0.03
    bank = _rigid_surfaces(f_r) + _soils(f_r)
    if kind == "wheeled":
        # table 4's harmonics are a track's links; table 1's turn a track's skid on asphalt
        # (tyres: Wong's rubber-on-asphalt i0 and mu_t)
        bank = [dataclasses.replace(h, vib_harmonics_db=NO_HARMONICS_DB) for h in bank]
        bank = [with_params(h, i0=0.1, mu_t=0.7) if h.name == "asphalt" else h for h in bank]
    return bank


def _rigid_surfaces(f_r: float) -> list[Hypothesis]:
    """Wong's rigid surfaces; ``f_r`` the running gear's rolling resistance on pavement."""
    return [
        _rigid(
            "asphalt",
            "asphalt",
            "Wong; seed 002 tables 1, 4",
            f_r=f_r,
            mu=0.85,
            i0=0.171,
            mu_t=0.852,
            vib_db=10.67,
            vib_harmonics_db=_harmonics("asphalt"),
        ),
        _rigid(
            "flooring", "flooring", "Wong (rubber on concrete)", f_r=f_r, mu=0.7, i0=0.1, mu_t=0.6
        ),
        _rigid(
            "ice",
            "ice",
            "Wong (rubber on ice)",
            f_r=0.015,
            mu=0.15,
            i0=0.1,
            mu_t=0.15,
            ranges={"mu": (0.05, 0.35), "mu_t": (0.05, 0.4)},
        ),
    ]


def _soils(f_r: float) -> list[Hypothesis]:
    """The deformable soils: Bekker and shear values from Wong's table, ``f_s`` seed 002
    table 2 (its excess over asphalt plus asphalt's ``f_r``), shear and ``mu_t`` updated by
    table 1 (:func:`literature_hypotheses`)."""
    W = "Wong table 2.2-2.4"
    soil_rng = {"phi_deg": (20.0, 40.0), "c": (0.0, 5.0)}
    clay_rng = {"phi_deg": (4.0, 20.0), "c": (1.0, 25.0), "k_phi": (50.0, 2000.0)}
    return [
        _soil(
            "gravel",
            "gravel",
            "firm frictional soil (no Bekker entry); seed 002 tables 1, 2, 4",
            n=0.8,
            k_c=5.0,
            k_phi=4000.0,
            c=0.0,
            phi_deg=35.32,
            K=0.0299,
            f_s=f_r + 0.031,
            mu_t=1.035,
            vib_db=1.797,
            vib_harmonics_db=_harmonics("gravel"),
            ranges={"phi_deg": (30.0, 46.0), "c": (0.0, 2.0), "k_phi": (1000.0, 10000.0)},
        ),
        _soil(
            "mud",
            "mud",
            f"{W}: clayey soil (55 % moisture); seed 002 tables 1, 2, 4",
            n=0.7,
            k_c=16.03,
            k_phi=1262.0,
            c=1.0,
            phi_deg=9.03,
            K=0.0242,
            f_s=f_r + 0.162,
            mu_t=0.901,
            vib_db=-6.794,
            vib_harmonics_db=_harmonics("mud"),
            vib_fc=7.3,
            ranges=clay_rng,
        ),
        _soil(
            "sand",
            "sand",
            f"{W}: dry sand; seed 002 tables 1, 2, 4",
            n=1.1,
            k_c=0.99,
            k_phi=1528.0,
            c=0.719,
            phi_deg=27.45,
            K=0.0293,
            f_s=f_r + 0.288,
            mu_t=0.678,
            vib_db=10.37,
            vib_harmonics_db=_harmonics("sand"),
            ranges={"phi_deg": (25.0, 38.0), "c": (0.0, 2.0), "k_phi": (1000.0, 6000.0)},
        ),
        _soil(
            "sandy_loam",
            "sandy_loam",
            f"{W}: sandy loam (15 % moisture)",
            n=0.7,
            k_c=5.27,
            k_phi=1515.0,
            c=1.72,
            phi_deg=29.0,
            K=0.01,
            f_s=0.05,
            mu_t=0.5,
            ranges=soil_rng,
        ),
        _soil(
            "snow",
            "snow",
            f"{W}: snow (US)",
            n=1.6,
            k_c=4.37,
            k_phi=196.7,
            c=1.03,
            phi_deg=19.7,
            K=0.05,
            f_s=0.1,
            mu_t=0.3,
            ranges={"phi_deg": (10.0, 28.0), "c": (0.0, 4.0), "k_phi": (50.0, 700.0)},
        ),
    ]


def generic_hypotheses(terrain: str) -> list[Hypothesis]:
    """Broad priors for a label with no literature model: one soil over the whole ranges."""
    return [
        _soil(
            f"{terrain}/generic",
            terrain,
            "generic: the literature ranges",
            n=0.8,
            k_c=10.0,
            k_phi=1000.0,
            c=2.0,
            phi_deg=25.0,
            K=0.02,
            f_s=0.1,
            mu_t=0.6,
        ),
    ]
