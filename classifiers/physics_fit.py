"""Bounded MAP fits of the physics hypotheses and of the vehicle's running gear.

Each free physical parameter is mapped to ``z = (p - lo) / (hi - lo)`` over its literature
range ``[lo, hi]`` (:data:`~.terramechanics.RANGES`), bounded to [0, 1] in the solver
(``scipy.optimize.least_squares``, trust-region reflective) and held by a Gaussian prior
at its literature value with a spread of a quarter of the range: the data move a
parameter only as far as they can identify it, and never out of its range.

Residuals are the channels :data:`~.terramechanics.CHANNELS` a window measured, each over
its measurement noise; the vibration level (linear in the operating point) is solved in
closed form. The posterior spread of the parameters is ``(J_d^T J_d / g + J_p^T J_p)^-1``
at the optimum (data and prior rows of the Jacobian), the data's information divided by
``g``, the windows per run: windows of one run share its payload, moisture and drivetrain
temperature, so a run, not a window, is the independent sample. It never exceeds the prior.

The channel spreads left after the fit, straight and turning, are floored at the
measurement noise shared by every terrain (:func:`share_noise_floor`); their correlation is
:mod:`.residual_correlation`'s.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from tracksense.classifiers import terramechanics as tm
from tracksense.classifiers.operating_point import operating_point
from tracksense.classifiers.residual_correlation import N_KINDS, TURN_SPLIT, maneuver_kind
from tracksense.config import VehicleConfig
from tracksense.errors import ModelError

__all__ = [
    "PRIOR_SPREAD",
    "fit_discrepancy",
    "fit_hypothesis",
    "fit_vibration",
    "gear_from_dict",
    "hypothesis_from_dict",
    "share_noise_floor",
    "spread_support",
    "zero_shot_sigma",
]

PRIOR_SPREAD = 0.25  # prior sd of a parameter, in units of its literature range
# Running gear: f0, f1 [s/m], current offset [A]; bounds and prior spreads (Wong: internal
# resistance of rubber tracks a few % to ~30 % of the load, growing with speed).
GEAR_BOUNDS = {"f0": (0.0, 0.4), "f1": (0.0, 0.3), "current_offset": (-6.0, 6.0)}
GEAR_PRIOR_SD = {"f0": 0.15, "f1": 0.1, "current_offset": 3.0}
# Spread a terrain adds to each channel beyond the measurement noise, before any fit
# (patchiness and moisture: about 15 % of mu_r, 1.5 A, 5 cm of B_s, 6 dB).
PRIOR_MODEL_SIGMA = (0.05, 1.5, 0.05, 6.0)
_MIN_ROWS = 3
# windows and runs of a terrain and maneuver kind before its spread counts as estimated:
# an RMS on d degrees of freedom is within 1/sqrt(2 d) of the spread, 30 % at 6
SPREAD_MIN_ROWS, SPREAD_MIN_RUNS = 6, 2


def _channel_sd(h: tm.Hypothesis, tau: np.ndarray) -> dict[str, np.ndarray]:
    sig_t = h.sigma if h.sigma_turn is None else h.sigma_turn
    return {
        c: np.sqrt((1 - tau) * h.sigma[k] ** 2 + tau * sig_t[k] ** 2)
        for k, c in enumerate(tm.CHANNELS)
    }


def fit_vibration(
    h: tm.Hypothesis, U: dict[str, np.ndarray], y: np.ndarray | None, vehicle: VehicleConfig
) -> tm.Hypothesis:
    """The first harmonic's model (:func:`~.terramechanics.harmonic_level`): the hull mode
    (``vib_fc``, ``vib_zeta``) on a grid inside its range, held by a prior at the
    hypothesis's values; level and turn change by ridge least squares toward the prior."""
    if y is None:
        return h
    s, tau = operating_point(U, vehicle)
    ok = np.isfinite(y) & np.isfinite(s) & np.isfinite(tau)
    if ok.sum() < _MIN_ROWS:
        return h
    s, tau, y = s[ok], tau[ok], y[ok]
    noise = h.sigma[3]
    prior = np.array([h.vib_db, 2.0, h.vib_turn])
    P = np.diag(1.0 / np.array([10.0, 1.0, 10.0]) ** 2)  # dB broad; exponent 2 +/- 1
    (f_lo, f_hi), (z_lo, z_hi) = tm.VIB_RANGES["vib_fc"], tm.VIB_RANGES["vib_zeta"]
    best = (np.inf, h)
    for fc in np.linspace(f_lo, f_hi, 27):
        for zeta in (0.03, 0.06, 0.1, 0.15, 0.2, 0.3, 0.45, 0.7):
            trial = dataclasses.replace(
                h, vib_fc=float(fc), vib_zeta=zeta, vib_db=0.0, vib_exponent=0.0, vib_turn=0.0
            )
            shape = tm.harmonic_level(trial, s, np.zeros_like(s), vehicle)
            A = np.column_stack([np.ones_like(s), s, tau]) / noise
            r0 = (y - shape) / noise
            coef = np.linalg.solve(A.T @ A + P, A.T @ r0 + P @ prior)
            cost = float(np.sum((r0 - A @ coef) ** 2) + (coef - prior) @ P @ (coef - prior))
            cost += ((fc - h.vib_fc) / (PRIOR_SPREAD * (f_hi - f_lo))) ** 2
            cost += ((zeta - h.vib_zeta) / (PRIOR_SPREAD * (z_hi - z_lo))) ** 2
            if cost < best[0]:
                fit = dataclasses.replace(
                    trial,
                    vib_db=float(coef[0]),
                    vib_exponent=float(coef[1]),
                    vib_turn=float(coef[2]),
                )
                best = (cost, fit)
    return best[1]


def _residual_sigma(
    h: tm.Hypothesis,
    Y: dict[str, np.ndarray],
    U: dict[str, np.ndarray],
    vehicle: VehicleConfig,
    gear: tm.RunningGear,
    floor: tuple[tuple[float, ...], tuple[float, ...]],
) -> tm.Hypothesis:
    """Channel spreads: RMS residual in straight motion and in turns, floored at ``floor``
    (NaN: no floor, and NaN where the channel was not measured)."""
    pred = input_variance_forward(h, U, vehicle, gear)
    _, tau = operating_point(U, vehicle)
    sig, sig_t = list(floor[0]), list(floor[1])
    for k, c in enumerate(tm.CHANNELS):
        if c not in Y:
            continue
        r2 = np.maximum((Y[c] - pred[c][0]) ** 2 - pred[c][1], 0.0)  # net of the input's
        ok = np.isfinite(r2)
        turn = tau >= TURN_SPLIT
        pooled = np.sqrt(np.mean(r2[ok])) if ok.sum() >= _MIN_ROWS else None
        for target, sel in ((sig, ok & ~turn), (sig_t, ok & turn)):
            rms = np.sqrt(np.mean(r2[sel])) if sel.sum() >= _MIN_ROWS else pooled
            if rms is not None:
                target[k] = float(np.fmax(rms, target[k]))
    return dataclasses.replace(h, sigma=tuple(sig), sigma_turn=tuple(sig_t))


def fit_hypothesis(
    h: tm.Hypothesis,
    Y: dict[str, np.ndarray],
    U: dict[str, np.ndarray],
    vehicle: VehicleConfig,
    gear: tm.RunningGear,
    *,
    fit_gear: bool,
    n_runs: int,
    max_nfev: int,
) -> tuple[tm.Hypothesis, tm.RunningGear]:
    """MAP fit of ``h``'s free parameters (and of the running gear with ``fit_gear``).

    Parameters
    ----------
    h : Hypothesis
        Prior values and ranges.
    Y : dict channel -> array
        The windows' measured channels (NaN = not measured in that window).
    U : dict of arrays
        Their operating points (terramechanics.INPUT_COLUMNS, optional payload_kg).
    gear : RunningGear
        The running gear (the prior of a fit with ``fit_gear``).
    n_runs : int
        Recordings the windows come from (the independent samples).

    Returns
    -------
    (Hypothesis, RunningGear)
        With ``param_sd``, channel sigmas and the fitted vibration model.
    """
    from scipy.optimize import least_squares

    h = fit_vibration(h, U, Y.get("acc_h1_db"), vehicle)
    free = [p for p in h.free if p in h.params]
    lo = np.array([h.range_of(p)[0] for p in free])
    hi = np.array([h.range_of(p)[1] for p in free])
    z0 = np.clip((np.array([h.params[p] for p in free]) - lo) / (hi - lo), 0.0, 1.0)
    gnames = list(GEAR_BOUNDS) if fit_gear else []
    g_lo = np.array([GEAR_BOUNDS[g][0] for g in gnames])
    g_hi = np.array([GEAR_BOUNDS[g][1] for g in gnames])
    g0 = np.array([getattr(gear, g) for g in gnames])
    g_sd = np.array([GEAR_PRIOR_SD[g] for g in gnames])
    _, tau = operating_point(U, vehicle)
    v_in = input_variance_forward(h, U, vehicle, gear)
    sd = {c: np.sqrt(v**2 + v_in[c][1]) for c, v in _channel_sd(h, tau).items()}
    channels = [c for c in tm.CHANNELS[:3] if c in Y]  # vibration: solved above

    def build(z: np.ndarray) -> tuple[tm.Hypothesis, tm.RunningGear]:
        vals = lo + z[: len(free)] * (hi - lo)
        hyp = tm.with_params(h, **dict(zip(free, map(float, vals), strict=True)))
        gz = z[len(free) :]
        g = dataclasses.replace(gear, **dict(zip(gnames, map(float, gz), strict=True)))
        return hyp, g

    def residuals(z: np.ndarray) -> np.ndarray:
        hyp, g = build(z)
        pred = tm.forward(hyp, U, vehicle, g)
        parts = []
        for c in channels:
            r = (Y[c] - pred[c][0]) / sd[c]
            parts.append(np.where(np.isfinite(r), r, 0.0))
        parts.append((z[: len(free)] - z0) / PRIOR_SPREAD)
        parts.append((z[len(free) :] - g0) / g_sd)
        return np.concatenate(parts)

    x0 = np.concatenate([z0, g0])
    bounds = (
        np.concatenate([np.zeros(len(free)), g_lo]),
        np.concatenate([np.ones(len(free)), g_hi]),
    )
    x0 = np.clip(x0, bounds[0] + 1e-9, bounds[1] - 1e-9)
    fit = least_squares(residuals, x0, bounds=bounds, method="trf", max_nfev=max_nfev)
    best, best_gear = build(fit.x)
    # Posterior spread of the parameters; windows of one run are not independent.
    n_win = sum(int(np.isfinite(Y[c]).sum()) for c in channels)
    inflate = max(1.0, n_win / max(len(channels), 1) / max(n_runs, 1))
    J = np.asarray(fit.jac)
    J_data, J_prior = J[: -len(fit.x)], J[-len(fit.x) :]
    try:  # the data's information shrinks by the inflation, the prior's does not
        cov = np.linalg.inv(J_data.T @ J_data / inflate + J_prior.T @ J_prior)
        spread = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    except np.linalg.LinAlgError:
        spread = np.full(len(fit.x), np.nan)
    param_sd = {p: float(spread[k] * (hi[k] - lo[k])) for k, p in enumerate(free)}
    best = dataclasses.replace(best, param_sd=param_sd)
    return best, best_gear


def residual_sigma(
    h: tm.Hypothesis,
    Y: dict[str, np.ndarray],
    U: dict[str, np.ndarray],
    vehicle: VehicleConfig,
    gear: tm.RunningGear,
) -> tm.Hypothesis:
    """``h`` with its channel spreads measured on its own windows (RMS residual, straight
    and turning); NaN where a channel was not measured (:func:`share_noise_floor` fills
    it)."""
    nan = (np.nan,) * len(tm.CHANNELS)
    return _residual_sigma(h, Y, U, vehicle, gear, (nan, nan))


def fit_discrepancy(
    h: tm.Hypothesis,
    Y: dict[str, np.ndarray],
    U: dict[str, np.ndarray],
    vehicle: VehicleConfig,
    gear: tm.RunningGear,
    *,
    n_runs: int,
    spread: dict[str, float] | None = None,
) -> tm.Hypothesis:
    """``h`` with its model discrepancy and the channel spreads left after it.

    The forward model is exact only in its physics: a drivetrain whose losses vary with
    load, a tyre instead of a track, an unmodelled vibration path leave a systematic
    error. Each channel's residual on the terrain's own windows is regressed on the
    operating point, ``r = b0 + b1 s + b2 tau`` (Kennedy and O'Hagan's discrepancy), by
    MAP: prior ``b0 ~ N(0, scale^2)``, ``scale`` the residual RMS about the physics (an
    error of the order of the scatter, no larger than ``spread``, the channel's standard
    deviation over all training windows), each slope's swing over the windows' spread of
    s and tau likewise; the
    data's information divided by the windows per run (a run, not a window, is the
    independent sample), so the physics carries what depends on load, grade, slip
    and sinkage and the discrepancy only what the runs show beyond it, linear in track
    speed and turn share. The physical parameters stay those of the physical fit.
    Spreads: the RMS left, straight and turning; NaN where a channel was not measured
    (:func:`share_noise_floor` fills it).
    """
    h = dataclasses.replace(h, discrepancy=())
    pred = input_variance_forward(h, U, vehicle, gear)
    s, tau = operating_point(U, vehicle)
    A_all = np.column_stack([np.ones_like(s), s, tau])
    turn = tau >= TURN_SPLIT
    coef, sig, sig_t = [], [], []
    for k, c in enumerate(tm.CHANNELS):
        r = Y[c] - pred[c][0] if c in Y else np.full(len(s), np.nan)
        ok = np.isfinite(r) & np.isfinite(A_all).all(axis=1)
        if ok.sum() < _MIN_ROWS:
            coef.append((0.0, 0.0, 0.0))
            sig.append(np.nan)
            sig_t.append(np.nan)
            continue
        A, x, v_in = A_all[ok], r[ok], pred[c][1][ok]
        noise = max(float(np.sqrt(np.mean(x**2))), 1e-9)
        g = max(1.0, ok.sum() / max(n_runs, 1))
        scale = min((spread or {}).get(c, PRIOR_MODEL_SIGMA[k]), noise)
        if not np.isfinite(scale) or scale <= 0:
            scale = PRIOR_MODEL_SIGMA[k]
        # each term's swing over the windows' own spread of s and tau at most the scale
        spread_op = np.maximum(A.std(axis=0)[1:], 1e-3)
        prior_sd = scale / np.r_[1.0, spread_op]
        P = np.diag((noise / prior_sd) ** 2)  # prior precision in units of the noise
        M = A.T @ A / g + P
        b = np.linalg.solve(M, A.T @ x / g)
        e = x - A @ b
        coef.append(tuple(map(float, b)))
        # degrees of freedom left to each window: 1 - its leverage under the MAP fit (the
        # fit pulls a few turn windows' residuals toward 0; sum e^2 / (n - p) unbiased)
        dof = 1.0 - np.einsum("ij,ji->i", A, np.linalg.solve(M, A.T)) / g
        # the spread the terrain adds, net of the operating point's own uncertainty
        # (forward's variance at zero spread: a window's unknown split of speed)
        e2 = np.maximum(e**2 - v_in, 0.0)
        pooled = float(np.sum(e2) / max(float(dof.sum()), 1.0))
        for target, sel in ((sig, ~turn[ok]), (sig_t, turn[ok])):
            target.append(_pooled_spread(e2[sel], dof[sel], pooled))
    return dataclasses.replace(
        h, discrepancy=tuple(coef), sigma=tuple(sig), sigma_turn=tuple(sig_t)
    )


def _pooled_spread(e2: np.ndarray, dof: np.ndarray, pooled_var: float) -> float:
    """RMS of residuals (squares ``e2``) over their degrees of freedom, a maneuver kind
    with fewer than ``SPREAD_MIN_ROWS`` of them topped up with the hypothesis's pooled
    variance (its own few windows cannot estimate a spread)."""
    d = float(dof.sum())
    top_up = max(0.0, SPREAD_MIN_ROWS - d)
    return float(np.sqrt((np.sum(e2) + top_up * pooled_var) / max(d, SPREAD_MIN_ROWS)))


def input_variance_forward(
    h: tm.Hypothesis, U: dict[str, np.ndarray], vehicle: VehicleConfig, gear: tm.RunningGear
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """:func:`~.terramechanics.forward` of ``h`` with no spread of its own: each channel's
    variance is then only what the window's operating point leaves uncertain."""
    zero = (0.0,) * len(tm.CHANNELS)
    return tm.forward(dataclasses.replace(h, sigma=zero, sigma_turn=zero), U, vehicle, gear)


def spread_support(
    Y: dict[str, np.ndarray],
    U: dict[str, np.ndarray],
    recording: np.ndarray,
    vehicle: VehicleConfig,
) -> np.ndarray:
    """Which (maneuver kind, channel) spreads of a terrain's windows estimate a spread, shape
    (N_KINDS, len(CHANNELS)): at least ``SPREAD_MIN_ROWS`` windows measured it, from at least
    ``SPREAD_MIN_RUNS`` runs (:func:`share_noise_floor` takes its floor from these)."""
    s, tau = operating_point(U, vehicle)
    kind = maneuver_kind(tau)
    ok_op = np.isfinite(s) & np.isfinite(tau)
    out = np.zeros((N_KINDS, len(tm.CHANNELS)), dtype=bool)
    for j, c in enumerate(tm.CHANNELS):
        if c not in Y:
            continue
        for k in range(N_KINDS):
            sel = np.isfinite(Y[c]) & ok_op & (kind == k)
            runs = len(np.unique(np.asarray(recording)[sel]))
            out[k, j] = sel.sum() >= SPREAD_MIN_ROWS and runs >= SPREAD_MIN_RUNS
    return out


def share_noise_floor(
    hyps: list[tm.Hypothesis], support: np.ndarray | None = None
) -> list[tm.Hypothesis]:
    """Every calibrated hypothesis's spreads floored at the measurement noise.

    The sensors' noise is common to every terrain, so it can be no larger than the
    smallest residual spread a terrain shows where its windows can estimate one
    (``support``, shape (len(hyps), N_KINDS, len(CHANNELS)), :func:`spread_support`;
    None: all): that minimum per channel and maneuver kind is the floor, and a spread from
    a few windows (biased low by the fit) is raised to it. The rigid reference's own spread
    is not: an outdoor reference
    surface (BorealTC's asphalt: mu_r RMS 0.16 against ice's 0.04) carries its own grade,
    patches and speeds, and flooring every terrain at it wastes the channels where a
    terrain is more repeatable. A channel a hypothesis never measured takes the broadest
    spread measured (nothing known about it).
    """
    if not hyps:
        return hyps
    out = []
    sig = np.array([h.sigma for h in hyps], dtype=float)
    sig_t = np.array([h.sigma if h.sigma_turn is None else h.sigma_turn for h in hyps], float)
    ok = np.ones((len(hyps), N_KINDS, sig.shape[1]), bool) if support is None else support
    for arr, good in ((sig, ok[:, 0]), (sig_t, ok[:, 1])):
        # fmin/fmax skip NaN (a column of NaN gives NaN, no warning)
        lo, hi = np.fmin.reduce(np.where(good, arr, np.nan), axis=0), np.fmax.reduce(arr, axis=0)
        lo = np.where(np.isfinite(lo), lo, np.fmin.reduce(arr, axis=0))  # none supported
        default = np.array(PRIOR_MODEL_SIGMA)
        lo, hi = np.where(np.isfinite(lo), lo, default), np.where(np.isfinite(hi), hi, default)
        arr[:] = np.where(np.isfinite(arr), np.fmax(arr, lo), hi)
    for k, h in enumerate(hyps):
        out.append(
            dataclasses.replace(
                h, sigma=tuple(map(float, sig[k])), sigma_turn=tuple(map(float, sig_t[k]))
            )
        )
    return out


def measurement_noise(
    h: tm.Hypothesis,
    Y: dict[str, np.ndarray],
    U: dict[str, np.ndarray],
    recording: np.ndarray,
    vehicle: VehicleConfig,
    gear: tm.RunningGear,
) -> tm.RunningGear:
    """The running gear with the measurement noise of the rigid reference: its residual
    spreads (straight, turning) and the run-to-run spread of the mu_r residual."""
    floor = tuple(0.01 * s for s in PRIOR_MODEL_SIGMA)
    fitted = _residual_sigma(h, Y, U, vehicle, gear, (floor, floor))
    run_sd = gear.run_sd_mu
    if "mu_r" in Y:
        r = Y["mu_r"] - tm.forward(h, U, vehicle, gear)["mu_r"][0]
        means = [np.nanmean(r[recording == rec]) for rec in np.unique(recording)]
        means = [m for m in means if np.isfinite(m)]
        if len(means) >= 2:
            run_sd = float(np.std(means, ddof=1))
    return dataclasses.replace(
        gear, sigma=fitted.sigma, sigma_turn=fitted.sigma_turn, run_sd_mu=run_sd
    )


def zero_shot_sigma(h: tm.Hypothesis, gear: tm.RunningGear) -> tm.Hypothesis:
    """Prior channel spreads: measurement noise plus the prior terrain spread."""
    sig = tuple(float(np.hypot(a, b)) for a, b in zip(gear.sigma, PRIOR_MODEL_SIGMA, strict=True))
    sig_t = tuple(
        float(np.hypot(a, b)) for a, b in zip(gear.sigma_turn, PRIOR_MODEL_SIGMA, strict=True)
    )
    return dataclasses.replace(h, sigma=sig, sigma_turn=sig_t)


def table_inputs(X: Any) -> dict[str, np.ndarray]:
    """Operating-point inputs of a feature table (the optional payload column included)."""
    U = {c: X[c].to_numpy(dtype=float) for c in tm.INPUT_COLUMNS}
    for c in (tm.LOAD_COLUMN, *tm.SHARE_COLUMNS):
        if c in X.columns:
            U[c] = X[c].to_numpy(dtype=float)
    return U


def prior_at(h: tm.Hypothesis) -> tm.Hypothesis:
    """``h`` as the prior of a refit: its fitted values as the centre, its literature
    ranges kept (a run's refit cannot leave them)."""
    return dataclasses.replace(h, param_sd={})


def hypothesis_from_dict(d: dict[str, Any]) -> tm.Hypothesis:
    """A hypothesis from its saved fields (a model file), or a one-line ModelError."""
    known = {f.name for f in dataclasses.fields(tm.Hypothesis)}
    if set(d) - known:  # e.g. the flat fields of the models before issue 15: retrain
        extra = ", ".join(sorted(set(d) - known))
        raise ModelError(f"physics model from an older version (hypothesis field {extra})")
    d = dict(d)
    d["sigma"] = tuple(d["sigma"])
    if d.get("sigma_turn") is not None:
        d["sigma_turn"] = tuple(d["sigma_turn"])
    d["ranges"] = {k: tuple(v) for k, v in d.get("ranges", {}).items()}
    d["discrepancy"] = tuple(tuple(map(float, c)) for c in d.get("discrepancy", ()))
    try:
        return tm.Hypothesis(**d)
    except (TypeError, ValueError) as err:
        raise ModelError(f"physics model: bad hypothesis ({err})") from err


def gear_from_dict(d: dict[str, Any]) -> tm.RunningGear:
    """The running gear from its saved fields, or a one-line ModelError."""
    d = dict(d)
    d["sigma"], d["sigma_turn"] = tuple(d["sigma"]), tuple(d["sigma_turn"])
    try:
        return tm.RunningGear(**d)
    except TypeError as err:
        raise ModelError(f"physics model: bad running gear ({err})") from err
