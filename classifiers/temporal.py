"""Temporal filters of per-window evidence: terrain persists from window to window.

One filter runs offline (``evaluate --temporal hmm``, :func:`filter_runs`) and live
(:class:`~tracksense.pipeline.live_core.LiveClassifier`, :meth:`update`), through the same
two methods: :meth:`evidence` turns a window's classifier output into tempered log-evidence,
:meth:`step` runs one predict/correct step on it (``None``: an invalid, gated or stale
window, prediction only).

:class:`HmmForwardFilter` is the forward pass of a hidden Markov model whose hidden state is
the terrain and whose transition matrix keeps the terrain with probability ``p_stay`` per
hop; the classifier's per-window probabilities are its emission likelihoods, with no class
prior divided out (the filter stores none, so none can come from test labels).
:class:`PhysicsRecursionFilter` is the physics classifier's own recursion over its
hypothesis bank (Ray's multiple-model filter); a calibrated bank's recursion reads its
likelihoods through the same temperature and uniform share as its per-window
probabilities.

Evidence is tempered by ``kappa``, the hops one window's samples span
(:func:`evidence_tempering`, overlap and causal context). Windows of one run also share its
payload, moisture and track tension, so a filter that mistakes a run does so with
growing confidence: a run is a mixture. With probability ``1 - f`` its windows are alike
as training runs' windows are, and the filter's accumulated evidence holds; with
probability f the run's shared effect misleads what its windows add up to, and all that is
known is the current window's own calibrated probability (:meth:`window_proba`; uniform on a
prediction-only step). The posterior reported is ``(1 - f) x+ + f p_window``, f the model's
``decision_fallback_`` fitted on held-out runs inside the training data
(:func:`~.decision_fit.fit_decision_fallback`). Model files from before it carry a uniform
share instead, ``decision_floor_`` (:func:`~.decision_fit.fit_decision_floor`; the arg-max
kept). The recursion itself runs on the unmixed belief.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "HmmForwardFilter",
    "PhysicsRecursionFilter",
    "TemporalFilter",
    "calibrated_hypothesis_evidence",
    "evidence_tempering",
    "filter_runs",
    "make_filter",
    "persistence_probability",
    "physics_model_of",
]

F64 = NDArray[np.float64]
# Smallest emission likelihood: one window's 0 must not lock the filter out of a class.
LIKELIHOOD_FLOOR = 1e-6
LOG_LIKELIHOOD_FLOOR = float(np.log(LIKELIHOOD_FLOOR))
MAX_DECISION_FLOOR = 0.5  # largest uniform share of a reported posterior


def persistence_probability(*, hop_s: float, dwell_s: float) -> float:
    """Probability that the terrain is the same one hop later, ``exp(-hop_s / dwell_s)``.

    Terrain changes as a Poisson process in time, ``dwell_s`` apart on average: the prior is
    set once in seconds and stays the same whatever window hop a model uses.

    Parameters
    ----------
    hop_s : float
        Window hop [s], > 0.
    dwell_s : float
        Mean time on one terrain [s], > 0 (``classification.terrain_dwell_s``).
    """
    if not (hop_s > 0 and dwell_s > 0):
        raise ValueError(f"hop_s and dwell_s must be > 0, got {hop_s} and {dwell_s}")
    return float(np.exp(-hop_s / dwell_s))


def evidence_tempering(*, window_s: float, hop_s: float, context_windows: int = 0) -> float:
    """Tempering ``kappa`` of the evidence: the hops that one window's samples span.

    A window's features see ``window_s`` of samples; with causal context of k windows (the
    current one included, ``features.context_windows``) its ``ctx_`` columns see
    ``window_s + (k - 1) hop_s``. Consecutive windows then share most of their samples, and
    multiplying their likelihoods as if independent counts each sample ``kappa`` times.
    Raising each likelihood to ``1 / kappa`` counts every sample once.

    Parameters
    ----------
    window_s, hop_s : float
        Window length and hop [s], > 0.
    context_windows : int
        Causal context length k of the model's features, in windows; 0 (or 1) for none.

    Returns
    -------
    float
        ``max(1, span / hop_s)``, dimensionless.
    """
    if not (window_s > 0 and hop_s > 0) or context_windows < 0:
        raise ValueError(
            f"window_s and hop_s must be > 0 and context_windows >= 0, got {window_s}, "
            f"{hop_s} and {context_windows}"
        )
    span = window_s + max(context_windows - 1, 0) * hop_s
    return max(1.0, span / hop_s)


class TemporalFilter(Protocol):
    """What the live loop and ``evaluate`` need of a temporal filter."""

    classes: list[str]

    def evidence(self, proba: ArrayLike, row: Any = None) -> ArrayLike:
        """Tempered log-evidence of one valid window."""
        ...

    def batch_evidence(self, proba: ArrayLike, X: Any = None) -> F64:
        """Tempered log-evidence of many windows, one row each."""
        ...

    def step(self, log_evidence: ArrayLike | None) -> F64:
        """One hop: predict, then correct with the evidence (None: predict only)."""
        ...

    def update(self, proba: ArrayLike | None, valid: bool, row: Any = None) -> F64:
        """One window: classifier output in, class posterior out."""
        ...

    def reset(self) -> None: ...


class HmmForwardFilter:
    """Forward pass of a terrain HMM with a persistence prior.

    Parameters
    ----------
    classes : sequence of str
        Class names, in the order of the probability vectors.
    p_stay : float
        Probability that the terrain is the same one hop later, in (0, 1].
    kappa : float
        Tempering of the evidence, >= 1: the likelihood enters as ``y ** (1 / kappa)``
        (:func:`evidence_tempering`).
    floor : float
        Uniform share of the reported posterior, in [0, 0.5] (the belief is not floored).
    fallback : float
        Share f of the window's own probability in the reported posterior, in [0, 1]
        (``floor + fallback <= 1``).

    Attributes
    ----------
    F : ndarray (K, K)
        Transition matrix, ``F[i, j] = P(terrain j at k | terrain i at k-1)``.
    x_prior, x_post : ndarray (K,)
        Predicted and posterior class probabilities of the last step.
    """

    def __init__(
        self,
        classes: Sequence[str],
        *,
        p_stay: float = 0.9,
        kappa: float = 1.0,
        floor: float = 0.0,
        fallback: float = 0.0,
    ) -> None:
        self.classes = [str(c) for c in classes]
        self.floor = _check_floor(floor)
        self.fallback = _check_fallback(fallback, self.floor)
        K = len(self.classes)
        if K < 1:
            raise ValueError("HmmForwardFilter needs at least one class")
        if not 0.0 < p_stay <= 1.0:
            raise ValueError(f"p_stay must be in (0, 1], got {p_stay}")
        if not kappa >= 1.0:
            raise ValueError(f"kappa must be >= 1, got {kappa}")
        self.p_stay = float(p_stay)
        self.kappa = float(kappa)
        off = (1.0 - p_stay) / (K - 1) if K > 1 else 0.0
        self.F = np.full((K, K), off)
        np.fill_diagonal(self.F, p_stay if K > 1 else 1.0)
        self._Ft = self.F.T.tolist()  # columns of F, for the float-arithmetic step
        self.reset()

    # the belief is kept as floats (a step is a few float operations on K values, cheaper
    # than numpy calls on K-element arrays); the arrays are views for callers
    @property
    def x_post(self) -> F64:
        return np.array(self._post)

    @property
    def x_prior(self) -> F64:
        return np.array(self._prior)

    def reset(self) -> None:
        """Back to the uniform belief (no window seen)."""
        K = len(self.classes)
        self._post: list[float] = [1.0 / K] * K
        self._prior: list[float] = list(self._post)

    def batch_evidence(self, proba: ArrayLike, X: Any = None) -> F64:
        """``log(max(p, floor)) / kappa`` per window and class, shape (n, K)."""
        p = np.asarray(proba, dtype=float)
        if p.ndim != 2 or p.shape[1] != len(self.classes) or not np.all(np.isfinite(p)):
            raise ValueError(f"proba must be rows of {len(self.classes)} finite values")
        # one window's arithmetic per row, so that offline and live evidence are the same bits
        # (np.log and math.log differ in the last bit for ~0.4 % of values)
        E = [self._tempered(row) for row in p.tolist()]
        return np.array(E, dtype=float).reshape(p.shape)

    def evidence(self, proba: ArrayLike, row: Any = None) -> list[float]:
        """:meth:`batch_evidence` of one window, in float arithmetic (the same values)."""
        p = _floats(proba)
        if len(p) != len(self.classes) or not all(map(math.isfinite, p)):
            raise ValueError(f"proba must be rows of {len(self.classes)} finite values")
        return self._tempered(p)

    def _tempered(self, p: list[float]) -> list[float]:
        # Likelihood: y ~ p(c | x) ** (1 / kappa), floored so no class is excluded
        return [math.log(max(v, LIKELIHOOD_FLOOR)) / self.kappa for v in p]

    def step(self, log_evidence: ArrayLike | None) -> F64:
        """One hop (offline and live alike, in float arithmetic on the K classes)."""
        x = self._post
        # Predict: x- = F^T x+   (terrain persists with p_stay, else moves uniformly)
        prior = [math.fsum(f * v for f, v in zip(col, x, strict=True)) for col in self._Ft]
        self._prior = prior
        if log_evidence is None:
            # No evidence: the posterior is the prediction (the prior is held).
            post = prior
        else:
            # Correct: x+ = y * x- / (y . x-)
            e = _floats(log_evidence)
            if len(e) != len(prior):
                raise ValueError(f"log-evidence must have {len(prior)} values, got {len(e)}")
            top = max(e)
            s = [math.exp(a - top) * b for a, b in zip(e, prior, strict=True)]
            total = sum(s)
            post = [v / total for v in s]
        self._post = post
        if self.fallback > 0.0:  # Report: (1 - f - floor) x+ + f p_window + floor / K
            window = self.window_proba(log_evidence)
            f, keep, share = self.fallback, 1.0 - self.fallback - self.floor, self.floor / len(post)
            return np.array([keep * v + f * u + share for v, u in zip(post, window, strict=True)])
        # Report: (1 - floor) x+ + floor / K
        if self.floor <= 0.0:
            return np.array(post)
        share = self.floor / len(post)
        return np.array([(1.0 - self.floor) * v + share for v in post])

    def window_proba(self, log_evidence: ArrayLike | None) -> list[float]:
        """The window's own probabilities from its evidence (``kappa`` undone; the
        likelihood floor kept); uniform for a prediction-only step."""
        K = len(self.classes)
        if log_evidence is None:
            return [1.0 / K] * K
        e = _floats(log_evidence)
        top = max(e)
        s = [math.exp((a - top) * self.kappa) for a in e]
        total = sum(s)
        return [v / total for v in s]

    def update(self, proba: ArrayLike | None, valid: bool, row: Any = None) -> F64:
        """One hop. ``proba`` is the classifier's output for the window (ignored if invalid).

        Returns the posterior ``x_post`` (a copy).
        """
        if not valid or proba is None:
            return self.step(None)
        return self.step(self.evidence(proba))


def _floats(v: ArrayLike) -> list[float]:
    """One row of values as floats (a list passes as it is)."""
    if isinstance(v, list) and all(type(a) is float for a in v):
        return v
    return np.asarray(v, dtype=float).ravel().tolist()  # type: ignore[no-any-return]


class PhysicsRecursionFilter:
    """The physics classifier's recursive posterior over its hypothesis bank.

    Switching prior ``Pi = (1 - eps) I + eps / (N - 1)`` over the N hypotheses, evidence
    ``l_j / kappa`` with the model's ``kappa``; class posterior = the sum over each class's
    hypotheses.

    A calibrated bank's recursion reads the calibrated evidence, as the HMM reads calibrated
    probabilities: the hypothesis log-likelihoods over the temperature T, and with the
    uniform share e a window is, with probability e, one that says nothing of the
    hypotheses (:func:`calibrated_hypothesis_evidence`). On BorealTC (run-grouped) the
    bank's T is 3-4: its raw log-likelihood ratios overstate what a window of a new run
    shows three- to four-fold, and multiplied over a run they put 1925 of 3065 decisions at
    0.99 confidence, 0.81 right.

    Parameters
    ----------
    model : PhysicsHypothesisClassifier
        A fitted physics classifier.
    floor : float
        Uniform share of the reported class posterior, in [0, 0.5].
    temperature : float
        Calibration temperature T > 0 of the evidence (1: the bank's own likelihoods).
    epsilon : float
        Calibration uniform share e of the evidence, in [0, 0.5].
    fallback : float
        Share f of the window's own class probability in the reported posterior, in [0, 1].
    """

    def __init__(
        self,
        model: Any,
        *,
        floor: float = 0.0,
        temperature: float = 1.0,
        epsilon: float = 0.0,
        fallback: float = 0.0,
    ) -> None:
        self.model = model
        self.floor = _check_floor(floor)
        self.fallback = _check_fallback(fallback, self.floor)
        if not (temperature > 0 and 0.0 <= epsilon <= MAX_DECISION_FLOOR):
            raise ValueError(
                f"temperature must be > 0 and epsilon in [0, {MAX_DECISION_FLOOR}], got "
                f"{temperature} and {epsilon}"
            )
        self.temperature = float(temperature)
        self.epsilon = float(epsilon)
        self.kappa = float(model.kappa)
        self.classes = [str(c) for c in model.classes_]
        N = len(model.log_prior_)
        eps = model.switching_eps if N > 1 else 0.0
        if not (math.isfinite(self.kappa) and self.kappa > 0 and 0.0 <= eps < 1.0):
            # outside, the recursion's rows are not probabilities: NaN posteriors
            raise ValueError(
                f"kappa must be > 0 and switching_eps in [0, 1), got {model.kappa} and {eps}"
            )
        self.Pi = np.full((N, N), eps / max(N - 1, 1))
        np.fill_diagonal(self.Pi, 1.0 - eps)
        self.reset()

    def reset(self) -> None:
        from scipy.special import logsumexp

        self.log_x_post: F64 = self.model.log_prior_ - logsumexp(self.model.log_prior_)

    def batch_evidence(self, proba: ArrayLike, X: Any = None) -> F64:
        """Calibrated ``l_j / kappa`` per window and hypothesis; ``X`` is the feature table."""
        if X is None:
            raise ValueError("the physics recursion scores the feature rows, not probabilities")
        ll = self.model.hypothesis_log_likelihood(X)
        return (
            calibrated_hypothesis_evidence(
                ll, self.model.log_prior_, self.temperature, self.epsilon
            )
            / self.kappa
        )

    def evidence(self, proba: ArrayLike, row: Any = None) -> F64:
        return self.batch_evidence(proba, row)[0]

    def step(self, log_evidence: ArrayLike | None) -> F64:
        from scipy.special import logsumexp

        # Predict: P-(j) = sum_i Pi_ij P(i)
        log_x = np.log(np.exp(self.log_x_post) @ self.Pi + 1e-300)
        if log_evidence is not None:
            # Correct: P(j) ~ exp(l_j / kappa) P-(j)
            log_x = log_x + np.asarray(log_evidence, dtype=float)
        self.log_x_post = log_x - logsumexp(log_x)
        # hypotheses -> classes (sum over each class's hypotheses), then the floor
        post = np.exp(self.model._class_sum(self.log_x_post[None, :]))[0]
        if self.fallback > 0.0:
            keep = 1.0 - self.fallback - self.floor
            window = self.window_proba(log_evidence)
            return keep * post + self.fallback * window + self.floor / len(post)
        return _floored(post, self.floor)

    def window_proba(self, log_evidence: ArrayLike | None) -> F64:
        """The window's own class probabilities: one step from the bank's prior on its
        evidence (``kappa`` undone), the calibrated probabilities' form; uniform for a
        prediction-only step."""
        from scipy.special import logsumexp

        K = len(self.classes)
        if log_evidence is None:
            return np.full(K, 1.0 / K)
        a = self.model.log_prior_ + self.kappa * np.asarray(log_evidence, dtype=float)
        return np.exp(self.model._class_sum((a - logsumexp(a))[None, :]))[0]

    def update(self, proba: ArrayLike | None, valid: bool, row: Any = None) -> F64:
        """One hop; ``row`` is the 1-row feature table (needed for the hypothesis scores)."""
        if not valid or row is None:
            return self.step(None)
        return self.step(self.evidence(proba, row))


def calibrated_hypothesis_evidence(
    log_lik: ArrayLike, log_prior: ArrayLike, temperature: float, epsilon: float
) -> F64:
    """Hypothesis log-likelihoods of a calibrated bank, (n, N), before tempering.

    ``log((1 - e) exp(l_j / T) / Z + e)``, ``Z = sum_i pi_i exp(l_i / T)`` per window: the
    likelihoods over the temperature, mixed with a likelihood that is the same for every
    hypothesis (a window that says nothing of them) with weight e. One step from the prior
    then gives ``(1 - e) r_c + e pi_c`` for class c, ``r`` the tempered posterior: the
    calibrated probabilities' form, temperature and share per hypothesis. ``e = 0``:
    ``l / T`` (Z is the same for every hypothesis and cancels in the recursion).
    """
    from scipy.special import logsumexp

    a = np.asarray(log_lik, dtype=float) / float(temperature)
    if epsilon <= 0.0:
        return a
    lp = np.asarray(log_prior, dtype=float)
    log_z = logsumexp(a + (lp - logsumexp(lp)), axis=1, keepdims=True)
    with np.errstate(invalid="ignore"):
        e = np.logaddexp(math.log1p(-epsilon) + a - log_z, math.log(epsilon))
    # a window that no hypothesis explains (every l_j = -inf) carries no evidence
    return np.where(np.isfinite(log_z), e, 0.0)


def _check_floor(floor: float) -> float:
    if not 0.0 <= floor <= MAX_DECISION_FLOOR:
        raise ValueError(f"floor must be in [0, {MAX_DECISION_FLOOR}], got {floor}")
    return float(floor)


def _check_fallback(fallback: float, floor: float) -> float:
    if not (0.0 <= fallback <= 1.0 and fallback + floor <= 1.0):
        raise ValueError(f"fallback must be in [0, 1 - floor], got {fallback} (floor {floor})")
    return float(fallback)


def _floored(post: F64, floor: float) -> F64:
    if floor <= 0.0:
        return post.copy()
    return (1.0 - floor) * post + floor / len(post)


def physics_model_of(model: Any) -> Any:
    """The physics classifier behind ``model`` (itself, or the one a calibration wraps), or
    None. Its recursion, not the HMM, filters it, calibrated or not."""
    for m in (model, getattr(model, "estimator_", None)):
        if m is not None and all(
            hasattr(m, a) for a in ("hypothesis_log_likelihood", "log_prior_", "_class_sum")
        ):
            return m
    return None


def make_filter(
    model: Any,
    *,
    p_stay: float = 0.9,
    kappa: float = 1.0,
    kind: str = "auto",
    calibration: tuple[float, float] | None = None,
) -> TemporalFilter:
    """The temporal filter for ``model``, with its fitted ``decision_fallback_`` and
    ``decision_floor_`` (default 0).

    The physics recursion for a physics classifier, calibrated or not (``kind="auto"`` or
    ``"physics"``), else the HMM forward filter (``"hmm"``, ``p_stay``, ``kappa``). The
    recursion of a calibrated bank reads the calibration's ``(temperature_, epsilon_)``, or
    ``calibration`` when given (an inner model, before its calibration is stored); the HMM
    is given calibrated probabilities by its caller.
    """
    floor = float(getattr(model, "decision_floor_", 0.0))
    fallback = float(getattr(model, "decision_fallback_", 0.0))
    physics = physics_model_of(model)
    if kind == "physics" and physics is None:
        raise ValueError(f"{type(model).__name__} has no physics recursion")
    if kind in ("auto", "physics") and physics is not None:
        if calibration is None and physics is not model:
            calibration = (
                float(getattr(model, "temperature_", 1.0)),
                float(getattr(model, "epsilon_", 0.0)),
            )
        T, e = (1.0, 0.0) if calibration is None else calibration
        return PhysicsRecursionFilter(
            physics, floor=floor, temperature=T, epsilon=e, fallback=fallback
        )
    return HmmForwardFilter(
        [str(c) for c in model.classes_],
        p_stay=p_stay,
        kappa=max(kappa, 1.0),
        floor=floor,
        fallback=fallback,
    )


def _run_order(runs: np.ndarray, t: np.ndarray) -> list[np.ndarray]:
    keys = np.asarray(runs).astype(str)
    out = []
    for r in np.unique(keys):
        idx = np.flatnonzero(keys == r)
        out.append(idx[np.argsort(t[idx], kind="stable")])
    return out


def filter_runs(
    filt: TemporalFilter,
    evidence: ArrayLike,
    valid: ArrayLike,
    runs: ArrayLike,
    t: ArrayLike,
) -> F64:
    """The filter over each run in time order, from its initial belief; rows in input order.

    Parameters
    ----------
    filt : TemporalFilter
        Reset at the start of every run.
    evidence : ndarray (n, M)
        Tempered log-evidence per window (:meth:`batch_evidence`); rows where ``valid`` is
        False are not read.
    valid : ndarray of bool (n,)
        False: an invalid or gated window, a prediction-only step (as live).
    runs : ndarray (n,)
        Recording of each window.
    t : ndarray (n,)
        Window start [s], the order within a run.

    Returns
    -------
    ndarray (n, K)
        Class posterior after each window.
    """
    E = np.asarray(evidence, dtype=float)
    ok = np.asarray(valid, dtype=bool)
    t = np.asarray(t, dtype=float)
    post = np.empty((len(ok), len(filt.classes)))
    for idx in _run_order(np.asarray(runs), t):
        filt.reset()
        for i in idx:
            post[i] = filt.step(E[i] if ok[i] else None)
    return post
