"""Physical estimates of the physics-hypothesis bank, per window, per run and per class.

What a fitted :class:`~.physics.PhysicsHypothesisClassifier` says about the ground beyond
its label: per window (:func:`window_estimates`) mu_R, its external part, the soil
parameters c, phi, k_phi and the drawbar-pull margin, each a mixture over the hypotheses
with its sigma; per recording (:func:`run_estimates`) the winning hypothesis refitted on
the run; out of fold over a cross-validation (:func:`out_of_fold_estimates`) and summarised
per class for the report (:func:`summarise_estimates`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from tracksense.classifiers import physics_fit as pf
from tracksense.classifiers import terramechanics as tm
from tracksense.config import VehicleConfig

__all__ = [
    "ESTIMATE_COLUMNS",
    "out_of_fold_estimates",
    "run_estimates",
    "summarise_estimates",
    "window_estimates",
]

# estimate(): value and sigma of each physical quantity
ESTIMATE_COLUMNS = ("mu_r", "mu_ground", "c_kpa", "phi_deg", "k_phi", "dp_w")


def window_estimates(
    X: Any,
    U: Any,
    P: np.ndarray,
    *,
    hypotheses: Sequence[tm.Hypothesis],
    gear: tm.RunningGear,
    vehicle: VehicleConfig,
) -> Any:
    """Per-window estimates (:meth:`~.physics.PhysicsHypothesisClassifier.estimate`): the
    hypotheses' predictions mixed by ``P`` (hypothesis posterior per window), ``U`` the
    windows' operating inputs (``X``'s columns of ``terramechanics.INPUT_COLUMNS``)."""
    import pandas as pd

    n, H = P.shape
    cols: dict[str, np.ndarray] = {}
    mu_m = np.zeros((n, H))
    rho_m = np.zeros((n, H))
    dp = np.zeros((n, H))
    dp_sd = np.zeros((n, H))
    x = tm.operating_inputs(U, vehicle)
    m_ratio = x["m"] / x["m_nom"]
    W_n = x["m"] * tm.G * x["cos"]
    internal = gear.internal(x["V"])
    for j, h in enumerate(hypotheses):
        rho_m[:, j] = tm.ground_resistance(h, W_n, vehicle)
        mu_m[:, j] = rho_m[:, j] + internal
        dp[:, j], dp_sd[:, j] = tm.traversability(h, U, vehicle)
    sig_mu = np.array([h.sigma[0] for h in hypotheses])
    mix_mu = np.sum(P * mu_m, axis=1)
    mix_var = np.sum(P * ((mu_m - mix_mu[:, None]) ** 2 + sig_mu**2), axis=1)
    # measured mu_r, back to the true weight and without the payload's f_x share
    meas = X["mu_r"].to_numpy(dtype=float) if "mu_r" in X.columns else np.full(n, np.nan)
    meas = (meas - (m_ratio - 1.0) * x["f_x"] / (tm.G * x["cos"])) / m_ratio
    noise = float(np.hypot(gear.sigma[0], gear.run_sd_mu)) / m_ratio
    have = np.isfinite(meas)
    cols["mu_r"] = np.where(have, meas, mix_mu)
    cols["mu_r_sigma"] = np.where(have, noise, np.sqrt(mix_var))
    cols["mu_ground"] = cols["mu_r"] - internal
    cols["mu_ground_sigma"] = cols["mu_r_sigma"]
    # where the window has no measured mu_r (a turn, a stop) mu_r and mu_ground are the
    # hypotheses' prediction, not a measurement
    cols["mu_r_source"] = np.where(have, "measured", "model").astype(object)
    soil = np.array([h.kind == "soil" for h in hypotheses])
    p_soil = P[:, soil].sum(axis=1) if soil.any() else np.zeros(n)
    for q, key in (("c_kpa", "c"), ("phi_deg", "phi_deg"), ("k_phi", "k_phi")):
        v = np.array([h.params.get(key, np.nan) for h in hypotheses])
        s = np.array([h.param_sd.get(key, 0.0) for h in hypotheses])
        mean = var = np.full(n, np.nan)
        if soil.any():
            with np.errstate(invalid="ignore", divide="ignore"):
                Ps = P[:, soil] / p_soil[:, None]
                mean = Ps @ v[soil]
                spread = (v[soil][None, :] - mean[:, None]) ** 2 + s[soil] ** 2
                var = np.sum(Ps * spread, axis=1)
        cols[q] = np.where(p_soil > 0.5, mean, np.nan)
        cols[f"{q}_sigma"] = np.where(p_soil > 0.5, np.sqrt(var), np.nan)
    dp_mean = np.sum(P * dp, axis=1)
    cols["dp_w"] = dp_mean
    cols["dp_w_sigma"] = np.sqrt(np.sum(P * ((dp - dp_mean[:, None]) ** 2 + dp_sd**2), axis=1))
    cols["p_rigid"] = 1.0 - p_soil
    names = np.array([h.name for h in hypotheses], dtype=object)
    cols["hypothesis"] = names[np.argmax(P, axis=1)]
    index = X.index if hasattr(X, "index") else None
    return pd.DataFrame(cols, index=index)


def run_estimates(
    X: Any,
    *,
    post: np.ndarray,
    ll: np.ndarray,
    est: Any,
    recording: str,
    names: Sequence[str],
    owner: np.ndarray,
    classes: np.ndarray,
    hypotheses: Sequence[tm.Hypothesis],
    gear: tm.RunningGear,
    vehicle: VehicleConfig,
    max_nfev: int,
) -> Any:
    """Per-recording estimates (:meth:`~.physics.PhysicsHypothesisClassifier.estimate_runs`)
    from the windows' class posterior ``post``, hypothesis log-likelihoods ``ll`` (prior
    included) and per-window estimates ``est``; ``owner`` maps a hypothesis to its class."""
    import pandas as pd

    rows = []
    for rec in pd.unique(X[recording]):
        sel = (X[recording] == rec).to_numpy()
        k = int(np.argmax(post[sel].mean(axis=0)))
        members = np.flatnonzero(owner == k)
        h = hypotheses[members[np.argmax(ll[sel][:, members].sum(axis=0))]]
        Xr = X[sel]
        U = pf.table_inputs(Xr)
        Y = {n: Xr[n].to_numpy(dtype=float) for n in names if n in tm.CHANNELS}
        fit, _ = pf.fit_hypothesis(
            pf.prior_at(h), Y, U, vehicle, gear, fit_gear=False, n_runs=1,
            max_nfev=max_nfev,
        )  # fmt: skip
        e = est[sel]
        ok = np.isfinite(e["mu_ground"]).to_numpy() & np.isfinite(Xr["mu_r"]).to_numpy()
        mu = e["mu_ground"].to_numpy()[ok] if "mu_r" in Xr.columns else np.array([])
        row: dict[str, Any] = {
            recording: rec,
            "label": classes[k],
            "hypothesis": h.name,
            "n_windows": int(sel.sum()),
        }
        tot = e["mu_r"].to_numpy()[ok] if mu.size else np.array([])
        if mu.size:
            row["mu_r"] = float(tot.mean())
            row["mu_ground"] = float(mu.mean())
            spread = float(mu.std(ddof=1) / np.sqrt(mu.size)) if mu.size > 1 else 0.0
            row["mu_ground_sigma"] = float(np.hypot(spread, gear.run_sd_mu))
            row["mu_r_sigma"] = row["mu_ground_sigma"]
        else:
            for q in ("mu_r", "mu_r_sigma", "mu_ground", "mu_ground_sigma"):
                row[q] = np.nan
        for q, key in (("c_kpa", "c"), ("phi_deg", "phi_deg"), ("k_phi", "k_phi"),
                       ("K", "K"), ("mu_t", "mu_t")):  # fmt: skip
            row[q] = fit.params.get(key, np.nan)
            row[f"{q}_sigma"] = fit.param_sd.get(key, 0.0) if key in fit.params else np.nan
        dp, dp_sd = tm.traversability(fit, U, vehicle)
        row["dp_w"], row["dp_w_sigma"] = float(np.nanmean(dp)), float(np.nanmean(dp_sd))
        rows.append(row)
    return pd.DataFrame(rows)


def out_of_fold_estimates(result: Any, rows: Any) -> tuple[Any, Any]:
    """Each window's :meth:`~.physics.PhysicsHypothesisClassifier.estimate` by the model of the fold
    that tested it (a cross-validation's ``EvaluationResult`` over ``rows``), and the
    windows' true labels: what :func:`summarise_estimates` takes."""
    import pandas as pd

    from tracksense.classifiers.temporal import physics_model_of

    parts = [
        physics_model_of(est).estimate(rows[result.fold == k])
        for k, est in enumerate(result.estimators)
        if (result.fold == k).any()
    ]
    est = pd.concat(parts).reindex(rows.index)
    return est, result.y_true


_SOIL_PARAMETERS = ("c_kpa", "phi_deg", "k_phi")
_MEASURED_MU = ("mu_r", "mu_ground")


def summarise_estimates(estimates: Any, labels: Any) -> dict[str, dict[str, Any]]:
    """Per label, what the report renders (pipeline/report.py): the ``physics_estimates``
    block of an evaluation's metrics (NaN-free, JSON-ready).

    Each :data:`ESTIMATE_COLUMNS` quantity is [mean, mean of the per-window sigmas] over
    the windows that have it, its window count under ``n`` and the spread (sd) of the
    windows' values under ``sd``. mu_r and mu_ground average the windows that measured
    mu_r (``mu_r_source``); a class with none gets the hypotheses' prediction, flagged by
    ``mu_r_measured`` 0. c, phi and k_phi appear only for a class most of whose windows
    are judged soil (``soil_windows`` of ``n_windows``): a rigid surface's would be the
    mean of its few windows taken for soil. ``mu_ground_negative`` counts the windows where
    the measurement is below the running gear's modelled internal resistance.
    """
    import pandas as pd

    out: dict[str, dict[str, Any]] = {}
    labels = pd.Series(np.asarray(labels).astype(str), index=estimates.index)
    for lab, g in estimates.groupby(labels):
        source = g["mu_r_source"] if "mu_r_source" in g.columns else None
        measured = np.ones(len(g), bool) if source is None else (source == "measured").to_numpy()
        soil = int(np.isfinite(g["c_kpa"].to_numpy(dtype=float)).sum())
        row: dict[str, Any] = {
            "n_windows": len(g),
            "mu_r_measured": int(measured.sum()),
            "soil_windows": soil,
            "mu_ground_negative": int((g["mu_ground"].to_numpy(dtype=float)[measured] < 0).sum()),
            "n": {},
            "sd": {},
        }
        for q in ESTIMATE_COLUMNS:
            v, s = g[q].to_numpy(dtype=float), g[f"{q}_sigma"].to_numpy(dtype=float)
            if q in _MEASURED_MU and measured.any():
                v, s = v[measured], s[measured]
            if q in _SOIL_PARAMETERS and 2 * soil <= len(g):
                continue
            ok = np.isfinite(v)
            if ok.any():
                row[q] = [float(v[ok].mean()), float(np.nanmean(s[ok]))]
                row["n"][q] = int(ok.sum())
                row["sd"][q] = float(v[ok].std(ddof=1)) if ok.sum() > 1 else 0.0
        out[str(lab)] = row
    return out
