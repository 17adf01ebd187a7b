"""Literature priors of the physics-hypothesis bank (physics-hypotheses.md section 4).

The default bank of :class:`~tracksense.classifiers.terramechanics.Hypothesis` objects, one
per distinct soil or rigid surface, with the literature values a fit starts from and the
per-terrain ranges it stays inside (:func:`literature_hypotheses`), and the broad priors of a
label the literature has no model for (:func:`generic_hypotheses`). The forward models these
parameters feed are in terramechanics.py.
"""

from __future__ import annotations

from typing import Any

from tracksense.classifiers.terramechanics import Hypothesis

__all__ = ["generic_hypotheses", "literature_hypotheses"]


def _rigid(name: str, terrain: str, source: str, **kw: Any) -> Hypothesis:
    vib = {k: kw.pop(k) for k in ("vib_db", "vib_fc") if k in kw}
    ranges = kw.pop("ranges", {})
    return Hypothesis(name, terrain, "rigid", dict(kw), ranges=ranges, source=source, **vib)


def _soil(name: str, terrain: str, source: str, **kw: Any) -> Hypothesis:
    vib = {k: kw.pop(k) for k in ("vib_db", "vib_fc") if k in kw}
    ranges = kw.pop("ranges", {})
    return Hypothesis(name, terrain, "soil", dict(kw), ranges=ranges, source=source, **vib)


def literature_hypotheses(kind: str = "tracked") -> list[Hypothesis]:
    """The default bank, one hypothesis per distinct soil, literature values as priors.

    Bekker and shear values: Wong's table (physics-hypotheses.md section 4). ``f_s``: the
    motion resistance beyond compaction of seed 002's vehicle, from its table 2 currents
    over asphalt through its drivetrain (sand +0.29, mud +0.16, gravel +0.03 per unit
    weight). Vibration: seed 002 table 4, first harmonic [dB]. ``kind``: "tracked" rubber
    tracks (f_r 0.03 on asphalt) or "wheeled" tyres (0.015).
    """
    f_r = 0.015 if kind == "wheeled" else 0.03
    return _rigid_surfaces(f_r) + _soils()


def _rigid_surfaces(f_r: float) -> list[Hypothesis]:
    """Wong's rigid surfaces; ``f_r`` the running gear's rolling resistance on pavement."""
    return [
        _rigid(
            "asphalt", "asphalt", "Wong; seed 002", f_r=f_r, mu=0.85, i0=0.1, mu_t=0.7, vib_db=10.67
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


def _soils() -> list[Hypothesis]:
    """The deformable soils: Bekker and shear values from Wong's table, ``f_s`` seed 002."""
    W = "Wong table 2.2-2.4"
    soil_rng = {"phi_deg": (20.0, 40.0), "c": (0.0, 5.0)}
    clay_rng = {"phi_deg": (4.0, 20.0), "c": (1.0, 25.0), "k_phi": (50.0, 2000.0)}
    return [
        _soil(
            "gravel",
            "gravel",
            "firm frictional soil (no Bekker entry); seed 002",
            n=0.8,
            k_c=5.0,
            k_phi=4000.0,
            c=0.5,
            phi_deg=38.0,
            K=0.02,
            f_s=0.03,
            mu_t=0.8,
            vib_db=1.797,
            ranges={"phi_deg": (30.0, 46.0), "c": (0.0, 2.0), "k_phi": (1000.0, 10000.0)},
        ),
        _soil(
            "mud",
            "mud",
            f"{W}: clayey soil (55 % moisture); seed 002",
            n=0.7,
            k_c=16.03,
            k_phi=1262.0,
            c=2.07,
            phi_deg=10.0,
            K=0.02,
            f_s=0.16,
            mu_t=0.8,
            vib_db=-6.794,
            vib_fc=7.3,
            ranges=clay_rng,
        ),
        _soil(
            "sand",
            "sand",
            f"{W}: dry sand; seed 002",
            n=1.1,
            k_c=0.99,
            k_phi=1528.0,
            c=1.04,
            phi_deg=28.0,
            K=0.025,
            f_s=0.29,
            mu_t=0.6,
            vib_db=10.37,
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
