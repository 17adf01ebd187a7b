"""Physics-hypothesis terrain classifier: a bank of per-terrain physical models.

Each hypothesis (:mod:`tracksense.classifiers.terramechanics`) predicts, for a window's
measured speed, turn rate and attitude, the channels mu_r, current_mean, equivalent_track
and acc_h1_db with a variance. A window is scored by the Gaussian log-likelihood of its
residuals, NaN channels skipped (physics-hypotheses.md eqs. 21-23):
l_j = -0.5 sum_f (r_f^2 / S_f + log(2 pi S_f)), S_f = sigma_model^2 + measurement variance.
Class score = log sum over its sub-hypotheses. Feature columns without a physical model
(and every column of a plain array) are scored by a per-hypothesis Gaussian fitted to the
class's windows.

:meth:`predict_proba` is the per-window posterior (one joint log-likelihood, sklearn
contract). :meth:`filter_proba` is the recursive posterior along each recording (ordered
by ``t_start``) with the switching prior Pi = (1-eps) I + eps/(N-1) and tempering kappa:
P_k(j) ~ exp(l_j / kappa) sum_i Pi_ij P_{k-1}(i).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import numpy as np
from sklearn.base import BaseEstimator, ClassifierMixin

from tracksense.classifiers import terramechanics as tm
from tracksense.classifiers.operating_point import (
    ConditionalGaussian,
    gauss_log_density,
    operating_point,
)
from tracksense.classifiers.reference import (
    FeatureTableMixin,
    JointLogLikelihoodMixin,
    _is_table,
    require_columns,
)
from tracksense.config import VehicleConfig
from tracksense.errors import FeatureError, ModelError

__all__ = ["PhysicsHypothesisClassifier"]

RECORDING = "recording"
T_START = "t_start"
VALID = "valid"
MEASUREMENT_VAR = {"equivalent_track": "equivalent_track_var"}
OP_COLUMNS = ("speed_mean", "yaw_rate_abs_mean")  # the operating point's inputs
_PRIOR_LOG_SD = 0.5  # prior spread of a positive parameter (log space)
_VAR_FLOOR = 1e-6


def _hyp_from_dict(d: dict[str, Any]) -> tm.Hypothesis:
    d = dict(d)
    kind = d.pop("kind")
    d["sigma"] = tuple(d["sigma"])
    if d.get("sigma_turn") is not None:
        d["sigma_turn"] = tuple(d["sigma_turn"])
    cls = {"rigid": tm.RigidSurface, "soil": tm.BekkerSoil}.get(kind)
    if cls is None:
        raise ModelError(f"unknown hypothesis kind {kind!r}")
    known = {f.name for f in dataclasses.fields(cls) if f.init}
    if set(d) - known:  # e.g. vib_slope of the speed-linear vibration model: retrain
        extra = ", ".join(sorted(set(d) - known))
        raise ModelError(f"physics model from an older version (hypothesis field {extra})")
    return cls(**d)


class PhysicsHypothesisClassifier(
    FeatureTableMixin, JointLogLikelihoodMixin, ClassifierMixin, BaseEstimator
):
    """Bank of terramechanics hypotheses scored by Gaussian residual likelihoods.

    Parameters
    ----------
    vehicle : VehicleConfig or None
        Vehicle constants; None loads the default vehicle config.
    hypotheses : list of Hypothesis or None
        The bank; None uses :func:`terramechanics.literature_hypotheses` for the labels it
        covers and two generic calibrated hypotheses for any other label.
    features : list of str or "physics"
        Columns scored; "physics" = :data:`terramechanics.CHANNELS`.
    switching_eps : float
        Probability of leaving a hypothesis between consecutive windows.
    kappa : float
        Tempering of the recursive update (about window / hop for overlapping windows).
    calibrate : bool
        Fit each hypothesis's parameters to its labelled windows by regularised least
        squares (literature values as prior); False keeps the literature values.
    max_nfev : int
        Function evaluations per hypothesis calibration.
    """

    _non_json_params = ("vehicle", "hypotheses")

    def __init__(
        self,
        vehicle: VehicleConfig | None = None,
        hypotheses: Sequence[tm.Hypothesis] | None = None,
        *,
        features: str | Sequence[str] = "physics",
        switching_eps: float = 0.02,
        kappa: float = 2.0,
        calibrate: bool = True,
        max_nfev: int = 40,
    ) -> None:
        self.vehicle = vehicle
        self.hypotheses = hypotheses
        self.features = features
        self.switching_eps = switching_eps
        self.kappa = kappa
        self.calibrate = calibrate
        self.max_nfev = max_nfev

    def _wanted(self, table: Any) -> list[str]:
        if self.features == "physics":
            return list(tm.CHANNELS)
        return super()._wanted(table)

    def _vehicle(self) -> VehicleConfig:
        if self.vehicle is not None:
            return self.vehicle
        from tracksense.config import load_vehicle_config

        return load_vehicle_config()

    def _inputs(self, X: Any) -> dict[str, np.ndarray] | None:
        """Model inputs from a table; None for an array or a table without physics channels."""
        if not _is_table(X) or not any(c in tm.CHANNELS for c in self.feature_names()):
            return None
        missing = [c for c in tm.INPUT_COLUMNS if c not in X.columns]
        if missing:
            raise FeatureError(
                f"{type(self).__name__}: feature table lacks column(s): {', '.join(missing)}"
            )
        return {c: X[c].to_numpy(dtype=float) for c in tm.INPUT_COLUMNS}

    # -- fitting ---------------------------------------------------------------------
    def fit(self, X: Any, y: Any = None) -> PhysicsHypothesisClassifier:
        """Build the hypothesis bank for the labels of ``y`` and calibrate it."""
        if not 0.0 <= self.switching_eps < 1.0 or self.kappa <= 0:
            raise ValueError("switching_eps must be in [0, 1) and kappa > 0")
        Xa, y_idx = self._fit_matrix(X, y)
        vehicle = self._vehicle()
        self.vehicle_name_ = vehicle.name
        self.vehicle_toml_ = vehicle.toml_text
        self._vehicle_cache = vehicle
        U = self._inputs(X)
        names = self.feature_names()
        self.physics_columns_ = [
            j for j, n in enumerate(names) if U is not None and n in tm.CHANNELS
        ]
        bank = list(self.hypotheses) if self.hypotheses is not None else tm.literature_hypotheses()
        hyps: list[tm.Hypothesis] = []
        owner: list[int] = []
        for k, label in enumerate(self.classes_):
            mine = [h for h in bank if h.terrain.lower() == str(label).lower()]
            mine = [dataclasses.replace(h, terrain=str(label)) for h in mine]
            if not mine:
                mine = tm.generic_hypotheses(str(label))
            rows = y_idx == k
            for h in mine:
                if self.calibrate and U is not None and self.physics_columns_:
                    h = self._calibrate(
                        h, Xa[rows], {c: v[rows] for c, v in U.items()}, vehicle, X, rows
                    )
                hyps.append(h)
                owner.append(k)
        self.hypotheses_ = hyps
        self.owner_ = np.asarray(owner, dtype=int)
        counts = np.bincount(y_idx, minlength=len(self.classes_)).astype(float)
        class_prior = counts / counts.sum()
        n_sub = np.bincount(self.owner_, minlength=len(self.classes_))
        self.log_prior_ = np.log(class_prior[self.owner_] / n_sub[self.owner_])
        # Columns without a terramechanics model: a per-class Gaussian conditioned on the
        # operating point (track speed, turn share) when the table carries it, since
        # vibration and current ripple scale with both (operating_point module).
        n_feat = Xa.shape[1]
        self.conditioned_ = bool(_is_table(X) and all(c in X.columns for c in OP_COLUMNS))
        spread = np.nanvar(Xa, axis=0) if len(Xa) > 1 else np.zeros(n_feat)
        floor = 1e-9 * np.where(np.isfinite(spread), spread, 0.0) + 1e-12
        Xe = Xa.copy()
        Xe[:, self.physics_columns_] = np.nan  # modelled by the hypotheses themselves
        cg = ConditionalGaussian.fit(
            Xe, y_idx, len(self.classes_), self._regressors(X), var_floor=floor
        )
        self.emp_coef_ = cg.coef[self.owner_]
        self.emp_var_ = cg.var[self.owner_]
        return self

    def _regressors(self, X: Any) -> tuple[np.ndarray, np.ndarray] | None:
        """Operating point (s, tau) of each row, or None for an unconditioned model."""
        if not getattr(self, "conditioned_", False):
            return None
        require_columns(X, list(OP_COLUMNS), type(self).__name__)
        U = {c: X[c].to_numpy(dtype=float) for c in OP_COLUMNS}
        s, tau = operating_point(U, self._vehicle_obj())
        return s, tau

    def _calibrate(
        self,
        h: tm.Hypothesis,
        Xa: np.ndarray,
        U: dict[str, np.ndarray],
        vehicle: VehicleConfig,
        X: Any,
        rows: np.ndarray,
    ) -> tm.Hypothesis:
        """MAP fit of the free physical parameters plus vibration and current offsets."""
        from scipy.optimize import least_squares

        names = self.feature_names()
        cols = {names[j]: j for j in self.physics_columns_}
        Y = {c: Xa[:, j] for c, j in cols.items()}
        free = list(h.free)
        theta0 = np.log([getattr(h, p) for p in free])
        lin0 = np.array([h.vib_db, h.vib_exponent, h.vib_turn, h.current_offset])
        # Broad priors: dB, dB per dB of track speed, dB, A.
        lin_sd = np.array([10.0, 2.0, 10.0, 10.0])
        # Weights from the hypothesis's own (prior) variances, straight/turn blended.
        sd = {c: np.sqrt(v) for c, (_, v) in tm.forward(h, U, vehicle).items()}

        def build(z: np.ndarray) -> tm.Hypothesis:
            vals = dict(zip(free, np.exp(z[: len(free)]), strict=True))
            vib, expo, turn, off = z[len(free) :]
            return dataclasses.replace(
                h, **vals, vib_db=vib, vib_exponent=expo, vib_turn=turn, current_offset=off
            )

        def residuals(z: np.ndarray) -> np.ndarray:
            pred = tm.forward(build(z), U, vehicle)
            parts = []
            for c in tm.CHANNELS:
                if c in Y:
                    r = (Y[c] - pred[c][0]) / sd[c]
                    parts.append(np.where(np.isfinite(r), r, 0.0))
            parts.append((z[: len(free)] - theta0) / _PRIOR_LOG_SD)
            parts.append((z[len(free) :] - lin0) / lin_sd)
            return np.concatenate(parts)

        z0 = np.concatenate([theta0, lin0])
        fit = least_squares(residuals, z0, method="trf", max_nfev=self.max_nfev, x_scale="jac")
        best = build(fit.x)
        # Model sigma per channel: RMS residual on the class's windows (with a floor), in
        # straight motion and in turns apart: a skid turn is a noisier operating point.
        pred = tm.forward(best, U, vehicle)
        _, tau = operating_point(U, vehicle)
        new_sig = list(h.sigma)
        new_turn = list(h.sigma if h.sigma_turn is None else h.sigma_turn)
        for k, c in enumerate(tm.CHANNELS):
            if c not in Y:
                continue
            r = Y[c] - pred[c][0]
            ok = np.isfinite(r)
            turn = tau >= 0.5
            for target, sel in ((new_sig, ok & ~turn), (new_turn, ok & turn), (None, ok)):
                if sel.sum() >= 3:
                    rms = float(max(np.sqrt(np.mean(r[sel] ** 2)), 0.05 * h.sigma[k]))
                    if target is None:  # too few windows of one kind: the pooled RMS
                        if (ok & ~turn).sum() < 3:
                            new_sig[k] = rms
                        if (ok & turn).sum() < 3:
                            new_turn[k] = rms
                    else:
                        target[k] = rms
        return dataclasses.replace(best, sigma=tuple(new_sig), sigma_turn=tuple(new_turn))

    # -- scoring ---------------------------------------------------------------------
    def hypothesis_log_likelihood(self, X: Any) -> np.ndarray:
        """Gaussian log-likelihood of each window under each hypothesis, (n, n_hyp)."""
        Xa = self._predict_matrix(X)
        n = Xa.shape[0]
        L = np.zeros((n, len(self.hypotheses_)))
        names = self.feature_names()
        U = self._inputs(X) if self.physics_columns_ else None
        if self.physics_columns_ and U is None:
            raise FeatureError(
                f"{type(self).__name__}: physics channels need a feature table "
                f"with columns {', '.join(tm.INPUT_COLUMNS)}"
            )
        extra = {}
        if _is_table(X):
            for c, vc in MEASUREMENT_VAR.items():
                if vc in X.columns:
                    extra[c] = np.nan_to_num(X[vc].to_numpy(dtype=float), nan=0.0)
        vehicle = self._vehicle_obj()
        for h_i, h in enumerate(self.hypotheses_):
            if U is not None:
                pred = tm.forward(h, U, vehicle)
                for j in self.physics_columns_:
                    mean, var = pred[names[j]]
                    S = var + extra.get(names[j], 0.0)
                    L[:, h_i] += gauss_log_density(Xa[:, j], mean, S, floor=_VAR_FLOOR)
        empirical = [j for j in range(Xa.shape[1]) if j not in self.physics_columns_]
        if empirical:
            # A window whose speed or yaw rate is NaN has no operating point: its conditioned
            # columns are skipped (a NaN mean scores 0), not scored as if at the reference.
            reg = self._regressors(X)
            cg = ConditionalGaussian(self.emp_coef_, self.emp_var_)
            L += cg.log_likelihood(Xa, reg, empirical)
        return L

    def _vehicle_obj(self) -> VehicleConfig:
        cached = getattr(self, "_vehicle_cache", None)
        if cached is None:
            from tracksense.config import parse_vehicle_config

            cached = parse_vehicle_config(self.vehicle_toml_, f"<model {self.vehicle_name_}>")
            self._vehicle_cache = cached
        return cached

    def _class_sum(self, logp_h: np.ndarray) -> np.ndarray:
        from scipy.special import logsumexp

        K = len(self.classes_)
        out = np.full((logp_h.shape[0], K), -np.inf)
        for k in range(K):
            out[:, k] = logsumexp(logp_h[:, self.owner_ == k], axis=1)
        return out

    def predict_joint_log_proba(self, X: Any) -> np.ndarray:
        """log P(class, window) = log sum_j in class P(j) exp(l_j)."""
        return self._class_sum(self.hypothesis_log_likelihood(X) + self.log_prior_)

    # -- recursive posterior ---------------------------------------------------------
    def filter_proba(self, X: Any) -> np.ndarray:
        """Recursive class posterior along each recording, rows in the input order.

        Rows are grouped by ``recording`` and ordered by ``t_start`` when those columns
        exist (else one sequence in row order); a row whose ``valid`` is False only runs
        the prediction step. The recursion is :class:`~.temporal.PhysicsRecursionFilter`,
        the one the live loop runs.
        """
        from tracksense.classifiers.temporal import PhysicsRecursionFilter, filter_runs

        n = len(X)
        table = _is_table(X)
        rec = X[RECORDING].to_numpy() if table and RECORDING in X.columns else np.zeros(n, int)
        t = X[T_START].to_numpy(dtype=float) if table and T_START in X.columns else np.arange(n)
        # An invalid window carries no evidence: only the prediction step runs.
        valid = X[VALID].to_numpy(dtype=bool) if table and VALID in X.columns else np.ones(n, bool)
        filt = PhysicsRecursionFilter(self)
        return filter_runs(filt, filt.batch_evidence(None, X), valid, rec, t)

    def predict_sequence(self, X: Any) -> np.ndarray:
        """Labels of the recursive posterior (:meth:`filter_proba`)."""
        post = self.filter_proba(X)
        return self.classes_[np.argmax(post, axis=1)]

    # -- physical estimates ----------------------------------------------------------
    def estimate_physics(self, X: Any) -> Any:
        """Per-window physical estimates under the posterior mixture of hypotheses.

        Columns: ``mu_r`` (measured if present, else the model mixture), ``mu_r_model``,
        ``c_kpa`` and ``phi_deg`` (soil hypotheses; NaN where a rigid surface dominates),
        ``p_rigid``, ``dp_w`` and ``dp_w_std`` (drawbar-pull margin DP/W and its spread).
        """
        import pandas as pd
        from scipy.special import softmax

        U = self._inputs(X)
        if U is None:
            raise FeatureError(
                f"{type(self).__name__}: estimate_physics needs a feature table "
                f"with columns {', '.join(tm.INPUT_COLUMNS)}"
            )
        P = softmax(self.hypothesis_log_likelihood(X) + self.log_prior_, axis=1)
        vehicle = self._vehicle_obj()
        n = P.shape[0]
        dp = np.zeros((n, len(self.hypotheses_)))
        mu = np.zeros_like(dp)
        soil = np.array([h.kind == "soil" for h in self.hypotheses_])
        for h_i, h in enumerate(self.hypotheses_):
            dp[:, h_i] = tm.traversability(h, U, vehicle)
            mu[:, h_i] = tm.forward(h, U, vehicle)["mu_r"][0]
        sig_mu = np.array([h.sigma[0] for h in self.hypotheses_])
        dp_mean = np.sum(P * dp, axis=1)
        dp_var = np.sum(P * ((dp - dp_mean[:, None]) ** 2 + sig_mu**2), axis=1)
        p_soil = P[:, soil].sum(axis=1) if soil.any() else np.zeros(n)
        c = np.array([getattr(h, "c", np.nan) for h in self.hypotheses_])
        phi = np.array([getattr(h, "phi_deg", np.nan) for h in self.hypotheses_])
        with np.errstate(invalid="ignore", divide="ignore"):
            Ps = P[:, soil] / p_soil[:, None]
            c_est = np.where(p_soil > 0.5, Ps @ c[soil], np.nan) if soil.any() else np.nan
            phi_est = np.where(p_soil > 0.5, Ps @ phi[soil], np.nan) if soil.any() else np.nan
        mu_model = np.sum(P * mu, axis=1)
        measured = X["mu_r"].to_numpy(dtype=float) if "mu_r" in X.columns else np.full(n, np.nan)
        return pd.DataFrame(
            {
                "mu_r": np.where(np.isfinite(measured), measured, mu_model),
                "mu_r_model": mu_model,
                "c_kpa": c_est * np.ones(n),
                "phi_deg": phi_est * np.ones(n),
                "p_rigid": 1.0 - p_soil,
                "dp_w": dp_mean,
                "dp_w_std": np.sqrt(dp_var),
            },
            index=X.index,
        )

    # -- persistence hooks -----------------------------------------------------------
    def _state(self) -> tuple[dict[str, Any], dict[str, np.ndarray], dict[str, str]]:
        state = {
            "hypotheses": [dataclasses.asdict(h) for h in self.hypotheses_],
            "physics_columns": list(self.physics_columns_),
            "vehicle_name": self.vehicle_name_,
            "conditioned": self.conditioned_,
        }
        arrays = {
            "owner": self.owner_,
            "log_prior": self.log_prior_,
            "emp_coef": self.emp_coef_,
            "emp_var": self.emp_var_,
        }
        return state, arrays, {"vehicle.toml": self.vehicle_toml_}

    def _restore(
        self, state: dict[str, Any], arrays: dict[str, np.ndarray], texts: dict[str, str]
    ) -> None:
        self.hypotheses_ = [_hyp_from_dict(d) for d in state["hypotheses"]]
        self.physics_columns_ = [int(j) for j in state["physics_columns"]]
        self.vehicle_name_ = str(state["vehicle_name"])
        self.vehicle_toml_ = texts["vehicle.toml"]
        self._vehicle_cache = None
        self.owner_ = arrays["owner"]
        self.log_prior_ = arrays["log_prior"]
        self.conditioned_ = bool(state.get("conditioned", False))
        if "emp_coef" in arrays:
            self.emp_coef_ = arrays["emp_coef"]
            self.emp_var_ = arrays["emp_var"]
        else:  # a file from before the operating-point model: constant Gaussians
            mean, var = arrays["emp_mean"], arrays["emp_var"]
            self.emp_coef_ = np.stack([mean, np.zeros_like(mean), np.zeros_like(mean)], axis=-1)
            self.emp_var_ = np.stack([var, var], axis=-1)
