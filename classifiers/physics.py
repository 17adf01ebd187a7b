"""Physics-hypothesis terrain classifier: a bank of per-terrain physical models.

Each hypothesis (:mod:`tracksense.classifiers.terramechanics`) is one terrain's physics -
Bekker compaction and Janosi-Hanamoto shear on soil, a rigid-surface law on pavement - with
parameters inside their literature ranges (:mod:`.physics_fit`: bounded MAP fits). The
vehicle's running gear (internal resistance ``f0 + f1 v``, current offset) is calibrated once,
on the rigid reference surface (``rigid_reference``), and shared by every hypothesis; its
residuals there give the zero-shot noise. For a window's operating point (speed, yaw rate,
grade, acceleration, payload) each hypothesis predicts ``mu_r``, ``current_mean``,
``equivalent_track`` and ``acc_h1_db``, plus its calibrated model discrepancy (linear in
track speed and turn share, :func:`.physics_fit.fit_discrepancy`), scored by the Gaussian
log-likelihood of the residuals (physics-hypotheses.md eqs. 21-23), S_f = the terrain's
residual spread (floored at the quietest terrain's: the sensors) + measurement variance.
Feature columns without a physical model (and every column of a plain array; by default
also the IMU band powers of the vehicle's excitation band) are scored by a per-class
Gaussian conditioned on the operating point
(:class:`~.operating_point.ConditionalGaussian`). The columns are scored (default
``residual_correlation=True``) as one Gaussian of covariance D R D, D =
diag(sqrt(S_f)), R the within-class correlation of the training residuals per maneuver kind
(straight, turn), shrunk toward independence as far as held-out runs ask
(:attr:`resid_corr_`), an unobserved column marginalised out
(:func:`.residual_correlation.joint_log_density`). Class score = log sum over its hypotheses.

:meth:`predict_proba` is the per-window posterior (one joint log-likelihood, sklearn
contract). :meth:`filter_proba` is the recursive posterior along each recording, the one
``live`` and ``evaluate`` run (:class:`~.temporal.PhysicsRecursionFilter`).
:meth:`estimate` gives per-window physical estimates with sigma (mu_R, c, phi, k_phi,
drawbar-pull margin); :meth:`estimate_runs` refits the winning hypothesis on each run.
"""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np
from sklearn.base import BaseEstimator, ClassifierMixin

from tracksense.classifiers import physics_estimates, soil_priors
from tracksense.classifiers import physics_fit as pf
from tracksense.classifiers import physics_likelihood as pl
from tracksense.classifiers import residual_correlation as rc
from tracksense.classifiers import terramechanics as tm
from tracksense.classifiers.operating_point import (
    ConditionalGaussian,
    blend_variance,
    design,
    operating_point,
)
from tracksense.classifiers.physics_vibration import excitation_band_columns
from tracksense.classifiers.reference import (
    FeatureTableMixin,
    JointLogLikelihoodMixin,
    is_table,
    require_columns,
)
from tracksense.config import VehicleConfig
from tracksense.errors import FeatureError, ModelError

__all__ = ["PhysicsHypothesisClassifier", "excitation_band_columns"]

RECORDING = "recording"
T_START = "t_start"
VALID = "valid"
MEASUREMENT_VAR = {"equivalent_track": "equivalent_track_var"}
OP_COLUMNS = ("speed_mean", "yaw_rate_abs_mean")  # the operating point's inputs
SOIL_MODELS = ("bekker", "rigid")
_VAR_FLOOR = 1e-6
# saved state's version: 2 from the sprocket-speed forward model (c265479), its discrepancy
# and noise floor; 3 from the window's stops, its unknown split of speed and the encoders'
# track speed (the body's solved from it); an older file predicts otherwise under this code
PHYSICS_STATE_VERSION = 3


class PhysicsHypothesisClassifier(
    FeatureTableMixin, JointLogLikelihoodMixin, ClassifierMixin, BaseEstimator
):
    """Bank of terramechanics hypotheses scored by Gaussian residual likelihoods.

    Parameters
    ----------
    vehicle : VehicleConfig or None
        Vehicle constants; None loads the default vehicle config.
    hypotheses : list of Hypothesis or None
        The bank; None uses :func:`soil_priors.literature_hypotheses` for the labels it
        covers and a generic soil hypothesis for any other label.
    features : list of str or "physics"
        Columns scored; "physics" = :data:`terramechanics.CHANNELS`.
    switching_eps : float
        Probability of leaving a hypothesis between consecutive windows.
    kappa : float
        Tempering of the recursive update (about window / hop for overlapping windows).
    calibrate : bool
        Fit each hypothesis's free parameters within their literature ranges (bounded MAP)
        to its labelled windows; False keeps the literature values (zero-shot: no terrain
        label is used, the class prior is uniform, columns without physics are not scored).
    calibrate_vehicle : bool
        Calibrate the running gear on the windows of ``rigid_reference`` (a vehicle
        calibration, not a terrain model); False keeps the uncalibrated default.
    rigid_reference : str
        Label of the rigid surface the running gear is calibrated on (case-insensitive).
    soil_model : {"bekker", "rigid"}
        "rigid" replaces every soil's Bekker and Janosi-Hanamoto laws by a rigid-surface
        law (the ablation of the terramechanics).
    max_nfev : int
        Function evaluations per hypothesis calibration.
    residual_correlation : bool
        Score a window's residuals with the training residuals' correlation per maneuver
        kind (:attr:`resid_corr_`, default); False scores them as independent channels,
        which counts the correlated band powers and vibration columns several times
        (BorealTC, 11 columns + band powers, uncalibrated run-grouped: 0.736 independent,
        0.795 correlated).
    model_discrepancy : bool
        Calibrate each hypothesis's systematic error on its windows, linear in the
        operating point (:func:`.physics_fit.fit_discrepancy`), on top of its physics;
        False scores the forward model's mean as it is (the ablation).
    vibration_bands : bool
        Add to the scored columns the IMU band powers of every axis whose band lies in the
        vehicle's ``fundamental_band_hz`` (:func:`excitation_band_columns`): the band where
        the ground excites the vehicle through its links or lugs. Each is a per-terrain
        Gaussian on the operating point; they correlate, so they want
        ``residual_correlation``.
    robust_likelihood : bool
        Score a window as a run the bank was not fitted on: a Student t of its class's
        training runs - 1 degrees of freedom (:mod:`.physics_likelihood`); False: Gaussian.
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
        calibrate_vehicle: bool = True,
        rigid_reference: str = "asphalt",
        soil_model: str = "bekker",
        max_nfev: int = 40,
        residual_correlation: bool = True,
        model_discrepancy: bool = True,
        vibration_bands: bool = True,
        robust_likelihood: bool = True,
    ) -> None:
        self.vehicle = vehicle
        self.hypotheses = hypotheses
        self.features = features
        self.switching_eps = switching_eps
        self.kappa = kappa
        self.calibrate = calibrate
        self.calibrate_vehicle = calibrate_vehicle
        self.rigid_reference = rigid_reference
        self.soil_model = soil_model
        self.max_nfev = max_nfev
        self.residual_correlation = residual_correlation
        self.model_discrepancy = model_discrepancy
        self.vibration_bands = vibration_bands
        self.robust_likelihood = robust_likelihood

    def _wanted(self, table: Any) -> list[str]:
        base = list(tm.CHANNELS) if self.features == "physics" else super()._wanted(table)
        if not self.vibration_bands:
            return base
        band = tuple(self._vehicle().features.fundamental_band_hz)
        return base + [c for c in excitation_band_columns(table.columns, band) if c not in base]

    def _vehicle(self) -> VehicleConfig:
        if self.vehicle is not None:
            return self.vehicle
        from tracksense.config import load_vehicle_config

        return load_vehicle_config()

    def _inputs(self, X: Any) -> dict[str, np.ndarray] | None:
        """Model inputs from a table; None for an array or a table without physics channels."""
        if not is_table(X) or not any(c in tm.CHANNELS for c in self.feature_names()):
            return None
        require_columns(X, list(tm.INPUT_COLUMNS), type(self).__name__)
        return pf.table_inputs(X)

    # -- fitting ---------------------------------------------------------------------
    def fit(self, X: Any, y: Any = None) -> PhysicsHypothesisClassifier:
        """Calibrate the running gear on the rigid reference, then each hypothesis."""
        if not 0.0 <= self.switching_eps < 1.0 or self.kappa <= 0:
            raise ValueError("switching_eps must be in [0, 1) and kappa > 0")
        if self.soil_model not in SOIL_MODELS:
            raise ValueError(f"soil_model must be one of {SOIL_MODELS}, got {self.soil_model!r}")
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
        bank = self._bank(vehicle)
        rec = (
            X[RECORDING].to_numpy().astype(str)
            if is_table(X) and RECORDING in X.columns
            else np.zeros(len(Xa)).astype(str)
        )
        order = self._class_order()
        hyps: dict[int, list[tm.Hypothesis]] = {}
        support: dict[int, np.ndarray] = {}  # spreads the class's windows can estimate
        gear = tm.RunningGear()
        for k in order:  # the rigid reference first: its fit calibrates the running gear
            label = str(self.classes_[k])
            mine = [h for h in bank if h.terrain.lower() == label.lower()]
            mine = [dataclasses.replace(h, terrain=label) for h in mine]
            if not mine:
                mine = soil_priors.generic_hypotheses(label)
                if self.soil_model == "rigid":
                    mine = [tm.as_rigid(h) for h in mine]
            rows = y_idx == k
            is_ref = label.lower() == self.rigid_reference.lower()
            fitted = []
            for h in mine:
                h, gear = self._fit_one(h, Xa, U, rows, rec, vehicle, gear, reference=is_ref)
                fitted.append(h)
            hyps[k] = fitted
            support[k] = self._support(Xa, U, rows, rec, vehicle)
        if not self.calibrate:  # zero-shot: prior spreads on top of the measurement noise
            hyps = {k: [pf.zero_shot_sigma(h, gear) for h in v] for k, v in hyps.items()}
        else:  # the measurement noise floors every terrain's spread
            ok = np.array([support[k] for k in order for _ in hyps[k]])
            flat = pf.share_noise_floor([h for k in order for h in hyps[k]], ok)
            it = iter(flat)
            hyps = {k: [next(it) for _ in hyps[k]] for k in order}
        self.gear_ = gear
        self.hypotheses_ = [h for k in range(len(self.classes_)) for h in hyps[k]]
        self.owner_ = np.array([k for k in range(len(self.classes_)) for _ in hyps[k]], dtype=int)
        counts = np.bincount(y_idx, minlength=len(self.classes_)).astype(float)
        class_prior = (
            counts / counts.sum() if self.calibrate else np.ones(len(counts)) / len(counts)
        )
        n_sub = np.bincount(self.owner_, minlength=len(self.classes_))
        self.log_prior_ = np.log(class_prior[self.owner_] / n_sub[self.owner_])
        self._fit_empirical(X, Xa, y_idx)
        self._fit_correlation(X, y_idx, rec)
        self.run_dof_ = np.full(len(self.owner_), np.inf)  # Gaussian while fitting
        if self.calibrate and self.robust_likelihood:
            self.run_dof_ = pl.run_degrees_of_freedom(self.owner_, y_idx, rec)
        return self

    def _support(
        self,
        Xa: np.ndarray,
        U: dict[str, np.ndarray] | None,
        rows: np.ndarray,
        rec: np.ndarray,
        vehicle: VehicleConfig,
    ) -> np.ndarray:
        if U is None or not rows.any():
            return np.zeros((rc.N_KINDS, len(tm.CHANNELS)), dtype=bool)
        names = self.feature_names()
        Y = {names[j]: Xa[rows, j] for j in self.physics_columns_}
        return pf.spread_support(Y, {c: v[rows] for c, v in U.items()}, rec[rows], vehicle)

    def _fit_correlation(self, X: Any, y_idx: np.ndarray, rec: np.ndarray) -> None:
        """The residuals' correlation per maneuver kind, from each training window's
        residuals under its own class's most likely hypothesis (identity zero-shot: no
        labelled window reaches a fitted quantity)."""
        n_feat = len(self.feature_names())
        self.resid_corr_ = np.tile(np.eye(n_feat), (rc.N_KINDS, 1, 1))
        if not self.residual_correlation or not self.calibrate or not len(y_idx):
            return
        Z, S, kind = self.standardised_residuals(X)
        independent = rc.joint_log_density(Z, S, self.resid_corr_, kind)
        mine = self.owner_[None, :] == y_idx[:, None]
        best = np.argmax(np.where(mine, independent, -np.inf), axis=1)
        own = Z[np.arange(len(y_idx)), best]
        self.resid_corr_ = rc.residual_correlation(own, y_idx, kind, rec)

    def _class_order(self) -> list[int]:
        ref = [
            k for k, c in enumerate(self.classes_) if str(c).lower() == self.rigid_reference.lower()
        ]
        return ref + [k for k in range(len(self.classes_)) if k not in ref]

    def _bank(self, vehicle: VehicleConfig) -> list[tm.Hypothesis]:
        if self.hypotheses is not None:
            bank = list(self.hypotheses)
        else:
            bank = soil_priors.literature_hypotheses(vehicle.vehicle.kind)
        if self.soil_model == "rigid":
            bank = [tm.as_rigid(h) for h in bank]
        return bank

    def _fit_one(
        self,
        h: tm.Hypothesis,
        Xa: np.ndarray,
        U: dict[str, np.ndarray] | None,
        rows: np.ndarray,
        rec: np.ndarray,
        vehicle: VehicleConfig,
        gear: tm.RunningGear,
        *,
        reference: bool,
    ) -> tuple[tm.Hypothesis, tm.RunningGear]:
        if U is None or not self.physics_columns_ or not rows.any():
            return h, gear
        names = self.feature_names()
        Y = {names[j]: Xa[rows, j] for j in self.physics_columns_}
        Ur = {c: v[rows] for c, v in U.items()}
        n_runs = len(np.unique(rec[rows]))
        if reference and self.calibrate_vehicle:
            # the vehicle's calibration: running gear and measurement noise, once
            h_fit, gear = pf.fit_hypothesis(
                h, Y, Ur, vehicle, gear, fit_gear=True, n_runs=n_runs, max_nfev=self.max_nfev
            )
            gear = pf.measurement_noise(h_fit, Y, Ur, rec[rows], vehicle, gear)
            gear = dataclasses.replace(gear, calibrated_on=str(h.terrain))
            h = h_fit if self.calibrate else h
        elif self.calibrate:
            h, _ = pf.fit_hypothesis(
                h, Y, Ur, vehicle, gear, fit_gear=False, n_runs=n_runs, max_nfev=self.max_nfev
            )
        if self.calibrate and self.model_discrepancy:
            with warnings.catch_warnings():  # a column with no finite value: NaN, said
                warnings.simplefilter("ignore", RuntimeWarning)  # by the fit, not numpy
                spread = {names[j]: float(np.nanstd(Xa[:, j])) for j in self.physics_columns_}
            h = pf.fit_discrepancy(h, Y, Ur, vehicle, gear, n_runs=n_runs, spread=spread)
        elif self.calibrate:
            h = pf.residual_sigma(h, Y, Ur, vehicle, gear)
        return h, gear

    def _fit_empirical(self, X: Any, Xa: np.ndarray, y_idx: np.ndarray) -> None:
        """Columns without a terramechanics model: a per-class Gaussian conditioned on the
        operating point (track speed, turn share) when the table carries it, since
        vibration and current ripple scale with both (operating_point module)."""
        n_feat = Xa.shape[1]
        self.conditioned_ = bool(is_table(X) and all(c in X.columns for c in OP_COLUMNS))
        with warnings.catch_warnings():  # all-NaN columns (no turn: no equivalent track)
            warnings.simplefilter("ignore", RuntimeWarning)
            spread = np.nanvar(Xa, axis=0) if len(Xa) > 1 else np.zeros(n_feat)
        floor = 1e-9 * np.where(np.isfinite(spread), spread, 0.0) + 1e-12
        Xe = Xa.copy()
        Xe[:, self.physics_columns_] = np.nan  # modelled by the hypotheses themselves
        if not self.calibrate:
            Xe[:] = np.nan  # zero-shot: no labelled window reaches a fitted quantity
        cg = ConditionalGaussian.fit(
            Xe, y_idx, len(self.classes_), self._regressors(X), var_floor=floor
        )
        self.emp_coef_ = cg.coef[self.owner_]
        self.emp_var_ = cg.var[self.owner_]

    def _regressors(self, X: Any) -> tuple[np.ndarray, np.ndarray] | None:
        """Operating point (s, tau) of each row, or None for an unconditioned model."""
        if not getattr(self, "conditioned_", False):
            return None
        require_columns(X, list(OP_COLUMNS), type(self).__name__)
        U = {c: X[c].to_numpy(dtype=float) for c in OP_COLUMNS}
        s, tau = operating_point(U, self._vehicle_obj())
        return s, tau

    # -- scoring ---------------------------------------------------------------------
    def _predictions(self, X: Any) -> tuple[np.ndarray, list[dict[str, Any]] | None]:
        """The feature matrix and each hypothesis's forward predictions (None: no physics)."""
        Xa = self._predict_matrix(X)
        U = self._inputs(X) if self.physics_columns_ else None
        if self.physics_columns_ and U is None:
            raise FeatureError(
                f"{type(self).__name__}: physics channels need a feature table "
                f"with columns {', '.join(tm.INPUT_COLUMNS)}"
            )
        if U is None:
            return Xa, None
        vehicle = self._vehicle_obj()
        return Xa, [tm.forward(h, U, vehicle, self.gear_) for h in self.hypotheses_]

    def standardised_residuals(self, X: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Residual over its sd of every scored column under every hypothesis.

        Returns
        -------
        Z, S : ndarray, shape (n, n_hyp, n_features)
            Standardised residual and variance (model spread + measurement variance for a
            physics channel, the class's conditional variance for any other column); NaN
            where the column is not observed or has no model.
        kind : ndarray of int, shape (n,)
            Maneuver kind of each window (:func:`.residual_correlation.maneuver_kind`).
        """
        Xa, preds = self._predictions(X)
        n, F = Xa.shape
        H = len(self.hypotheses_)
        mean = np.full((n, H, F), np.nan)
        S = np.full((n, H, F), np.nan)
        names = self.feature_names()
        extra = {}
        if is_table(X):
            for c, vc in MEASUREMENT_VAR.items():
                if vc in X.columns:
                    extra[c] = np.nan_to_num(X[vc].to_numpy(dtype=float), nan=0.0)
        tau = np.zeros(n)
        if preds is not None:
            _, tau = operating_point(self._inputs(X), self._vehicle_obj())
            for h_i, pred in enumerate(preds):
                for j in self.physics_columns_:
                    m, var = pred[names[j]]
                    mean[:, h_i, j] = m
                    S[:, h_i, j] = np.maximum(var + extra.get(names[j], 0.0), _VAR_FLOOR)
        empirical = [j for j in range(F) if j not in self.physics_columns_]
        if empirical:
            # A window whose speed or yaw rate is NaN has no operating point: its conditioned
            # columns are skipped (a NaN mean), not scored as if at the reference.
            reg = self._regressors(X)
            s_op, t_op = reg if reg is not None else (np.zeros(n), np.zeros(n))
            if preds is None and reg is not None:
                tau = t_op
            A = design(s_op, t_op)
            for j in empirical:
                mean[:, :, j] = A @ self.emp_coef_[:, j].T
                v = blend_variance(self.emp_var_[:, j, 0], self.emp_var_[:, j, 1], t_op[:, None])
                S[:, :, j] = np.maximum(v, 1e-12)
        with np.errstate(invalid="ignore"):
            Z = (Xa[:, None, :] - mean) / np.sqrt(S)
        return Z, S, rc.maneuver_kind(tau)

    def hypothesis_log_likelihood(self, X: Any) -> np.ndarray:
        """Log-likelihood of each window under each hypothesis, (n, n_hyp): its residuals as
        a Student t (:attr:`run_dof_`; inf: the Gaussian) of the training residuals'
        correlation (:attr:`resid_corr_`)."""
        Z, S, kind = self.standardised_residuals(X)
        dof = getattr(self, "run_dof_", np.full(len(self.hypotheses_), np.inf))
        return pl.student_t_log_density(Z, S, self.resid_corr_, kind, dof)

    def _vehicle_obj(self) -> VehicleConfig:
        cached = getattr(self, "_vehicle_cache", None)
        if cached is None:
            from tracksense.config import parse_vehicle_config

            cached = parse_vehicle_config(
                self.vehicle_toml_, f"<model {self.vehicle_name_}>", implausible="warn"
            )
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
        the one the live loop and ``evaluate`` run.
        """
        from tracksense.classifiers.temporal import PhysicsRecursionFilter, filter_runs

        n = len(X)
        table = is_table(X)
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
    def estimate(self, X: Any, proba: np.ndarray | None = None) -> Any:
        """Per-window physical estimates with their sigma, one row per window of ``X``.

        Columns ``<q>`` and ``<q>_sigma`` for each q of :data:`.physics_estimates.ESTIMATE_COLUMNS`:
        ``mu_r`` the motion resistance the motors pay per unit weight (payload included;
        measured in straight windows, else the model), ``mu_ground`` its external part
        (running gear removed: what the terrain costs), ``c_kpa``, ``phi_deg``, ``k_phi``
        (kN/m^(n+2)) of the soil hypotheses (NaN where a rigid surface holds most of the
        posterior), ``dp_w`` the drawbar-pull margin DP/W; then ``p_rigid`` and
        ``hypothesis`` (the most probable one). Mixtures over the hypotheses weighted by
        ``proba`` (hypothesis posterior per window; default: the per-window posterior).

        Live: call it with the 1-row feature table of a window (and, to follow the live
        recursion, ``proba`` = the filter's hypothesis posterior ``exp(log_x_post)``).
        """
        from scipy.special import softmax

        U = self._inputs(X)
        if U is None:
            raise FeatureError(
                f"{type(self).__name__}: estimate needs a feature table "
                f"with columns {', '.join(tm.INPUT_COLUMNS)} and the physics channels"
            )
        if proba is None:
            proba = softmax(self.hypothesis_log_likelihood(X) + self.log_prior_, axis=1)
        P = np.asarray(proba, dtype=float)
        return physics_estimates.window_estimates(
            X, U, P, hypotheses=self.hypotheses_, gear=self.gear_, vehicle=self._vehicle_obj()
        )

    def estimate_runs(self, X: Any) -> Any:
        """Per-recording estimates: the run's most probable hypothesis refitted on the run.

        The hypothesis is the arg-max of the run's mean class posterior (its most
        probable member); its free parameters are refitted on the run's windows inside
        their literature ranges, with the trained values as the prior (:mod:`.physics_fit`),
        and reported with the spread of that fit. ``mu_ground`` is the inverse-variance
        mean of the run's straight windows (:meth:`estimate`), its sigma the run-to-run
        spread of the running-gear calibration over the windows' own spread.

        Returns
        -------
        DataFrame, one row per recording: ``label`` (the decision), ``hypothesis``,
        ``mu_r`` (total, per unit true weight), ``mu_ground``, ``c_kpa``, ``phi_deg``,
        ``k_phi``, ``K``, ``mu_t``, ``dp_w``, each with ``_sigma``, and ``n_windows``.
        """
        if not is_table(X) or RECORDING not in X.columns:
            raise FeatureError(f"{type(self).__name__}: estimate_runs needs a 'recording' column")
        vehicle = self._vehicle_obj()
        names = self.feature_names()
        post = self.predict_proba(X)
        ll = self.hypothesis_log_likelihood(X) + self.log_prior_
        est = self.estimate(X)
        return physics_estimates.run_estimates(
            X,
            post=post,
            ll=ll,
            est=est,
            recording=RECORDING,
            names=names,
            owner=self.owner_,
            classes=self.classes_,
            hypotheses=self.hypotheses_,
            gear=self.gear_,
            vehicle=vehicle,
            max_nfev=self.max_nfev,
        )

    # -- persistence hooks -----------------------------------------------------------
    def _state(self) -> tuple[dict[str, Any], dict[str, np.ndarray], dict[str, str]]:
        state = {
            "physics_version": PHYSICS_STATE_VERSION,
            "hypotheses": [dataclasses.asdict(h) for h in self.hypotheses_],
            "gear": dataclasses.asdict(self.gear_),
            "physics_columns": list(self.physics_columns_),
            "vehicle_name": self.vehicle_name_,
            "conditioned": self.conditioned_,
        }
        arrays = {
            "owner": self.owner_,
            "log_prior": self.log_prior_,
            "emp_coef": self.emp_coef_,
            "emp_var": self.emp_var_,
            "resid_corr": self.resid_corr_,
            "run_dof": self.run_dof_,
        }
        return state, arrays, {"vehicle.toml": self.vehicle_toml_}

    def _restore(
        self, state: dict[str, Any], arrays: dict[str, np.ndarray], texts: dict[str, str]
    ) -> None:
        if "gear" not in state:
            raise ModelError("physics model from an older version (no running gear): retrain")
        version = state.get("physics_version", 0)
        if not isinstance(version, int) or version < PHYSICS_STATE_VERSION:
            raise ModelError("physics model from an older version (forward model): retrain")
        self.hypotheses_ = [pf.hypothesis_from_dict(d) for d in state["hypotheses"]]
        self.gear_ = pf.gear_from_dict(state["gear"])
        self.physics_columns_ = [int(j) for j in state["physics_columns"]]
        self.vehicle_name_ = str(state["vehicle_name"])
        self.vehicle_toml_ = texts["vehicle.toml"]
        self._vehicle_cache = None
        self.owner_ = arrays["owner"]
        self.log_prior_ = arrays["log_prior"]
        self.conditioned_ = bool(state.get("conditioned", False))
        self.emp_coef_ = arrays["emp_coef"]
        self.emp_var_ = arrays["emp_var"]
        n_feat = len(self.feature_names())
        eye = np.tile(np.eye(n_feat), (rc.N_KINDS, 1, 1))  # a model saved before: independent
        self.resid_corr_ = arrays.get("resid_corr", eye)
        self.run_dof_ = np.asarray(arrays.get("run_dof", np.full(len(self.owner_), np.inf)), float)
        if self.run_dof_.shape != self.owner_.shape:
            raise ModelError(f"physics model: run_dof of shape {self.run_dof_.shape}")
        if self.resid_corr_.shape != eye.shape:
            raise ModelError(f"physics model: resid_corr of shape {self.resid_corr_.shape}")
