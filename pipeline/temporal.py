"""Temporal filters of per-window class probabilities: terrain persists from window to window.

:class:`HmmForwardFilter` is the forward pass of a hidden Markov model whose hidden state is
the terrain and whose transition matrix keeps the terrain with probability ``p_stay`` per
hop. The classifier's per-window probabilities are its (scaled) emission likelihoods. An
invalid window carries no evidence: only the prediction step runs, so the prior is held
(and slowly relaxes towards uniform) until valid data returns.

:class:`PhysicsRecursionFilter` runs the physics classifier's own recursion
(:meth:`~tracksense.classifiers.physics.PhysicsHypothesisClassifier.filter_proba`, its
switching probability and tempering) one window at a time over its hypothesis bank.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "HmmForwardFilter",
    "PhysicsRecursionFilter",
    "TemporalFilter",
    "evidence_tempering",
    "make_filter",
    "persistence_probability",
]

F64 = NDArray[np.float64]
# Smallest emission likelihood: one window's 0 must not lock the filter out of a class.
LIKELIHOOD_FLOOR = 1e-6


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
    """Tempering ``kappa`` of the HMM evidence: the hops that one window's evidence spans.

    A window's features see ``window_s`` of samples; with causal context of k windows (the
    current one included, ``features.context_windows``) its ``ctx_`` columns see
    ``window_s + (k - 1) hop_s``. Consecutive windows then share most of their evidence, and
    multiplying their likelihoods as if independent counts each sample ``kappa`` times and
    makes the filtered belief overconfident. Raising each likelihood to ``1 / kappa`` counts
    every sample once. On BorealTC (1.7 s windows, k = 3; GBM, run-grouped, 2 fold seeds)
    kappa = 3 against 1 lifts the filtered accuracy from 0.915-0.916 to 0.932-0.936 and cuts its
    ECE from 0.060 to 0.023-0.032.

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
    """What the live loop needs of a temporal filter."""

    classes: list[str]

    def update(self, proba: ArrayLike | None, valid: bool, row: Any = None) -> F64:
        """One window: per-class probabilities in, posterior out."""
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
        Tempering of the evidence, >= 1: the likelihood enters as ``y ** (1 / kappa)``.
        Overlapping windows (and causal-context features) share samples, so consecutive
        windows are not independent evidence; :func:`evidence_tempering` gives the kappa
        that counts every sample once.
    class_prior : array_like, optional
        Class frequencies of the training data. The classifier's probabilities are
        posteriors under that prior, so they are divided by it to give likelihoods.
        Default: uniform (probabilities used as likelihoods).

    Attributes
    ----------
    F : ndarray (K, K)
        Transition matrix, ``F[i, j] = P(terrain j at k | terrain i at k-1)``.
    x_prior, x_post : ndarray (K,)
        Predicted and posterior class probabilities of the last update.
    """

    def __init__(
        self,
        classes: Sequence[str],
        *,
        p_stay: float = 0.9,
        kappa: float = 1.0,
        class_prior: ArrayLike | None = None,
    ) -> None:
        self.classes = [str(c) for c in classes]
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
        prior = np.full(K, 1.0 / K) if class_prior is None else np.asarray(class_prior, float)
        if prior.shape != (K,) or not np.all(prior > 0):
            raise ValueError("class_prior must hold one positive value per class")
        self.class_prior = prior / prior.sum()
        self.reset()

    def reset(self) -> None:
        """Back to the uniform belief (no window seen)."""
        K = len(self.classes)
        self.x_post: F64 = np.full(K, 1.0 / K)
        self.x_prior: F64 = self.x_post.copy()

    def update(self, proba: ArrayLike | None, valid: bool, row: Any = None) -> F64:
        """One hop. ``proba`` is the classifier's output for the window (ignored if invalid).

        Returns the posterior ``x_post`` (a copy).
        """
        # Predict: x- = F^T x+   (terrain persists with p_stay, else moves uniformly)
        self.x_prior = self.F.T @ self.x_post
        if not valid or proba is None:
            # No evidence: the posterior is the prediction (the prior is held).
            self.x_post = self.x_prior
            return self.x_post.copy()
        p = np.asarray(proba, dtype=float).ravel()
        if p.shape != self.x_prior.shape or not np.all(np.isfinite(p)):
            raise ValueError(f"proba must be {len(self.classes)} finite values, got {p!r}")
        # Likelihood: y ~ (p(c | x) / p(c)) ** (1 / kappa), floored so no class is excluded
        y = np.maximum(p / self.class_prior, LIKELIHOOD_FLOOR) ** (1.0 / self.kappa)
        # Correct: x+ = y * x- / (y . x-)
        s = y * self.x_prior
        self.x_post = s / s.sum()
        return self.x_post.copy()


class PhysicsRecursionFilter:
    """The physics classifier's recursive posterior, one window at a time.

    The same two steps as ``PhysicsHypothesisClassifier.filter_proba`` over the model's
    hypothesis bank (``switching_eps``, ``kappa``, ``log_prior_``), so a streamed run gets
    the posterior the batch method gives; an invalid window runs only the prediction step.

    Parameters
    ----------
    model : PhysicsHypothesisClassifier
        A fitted physics classifier.
    """

    def __init__(self, model: Any) -> None:
        self.model = model
        self.classes = [str(c) for c in model.classes_]
        N = len(model.log_prior_)
        eps = model.switching_eps if N > 1 else 0.0
        self.Pi = np.full((N, N), eps / max(N - 1, 1))
        np.fill_diagonal(self.Pi, 1.0 - eps)
        self.reset()

    def reset(self) -> None:
        from scipy.special import logsumexp

        self.log_x_post: F64 = self.model.log_prior_ - logsumexp(self.model.log_prior_)

    def update(self, proba: ArrayLike | None, valid: bool, row: Any = None) -> F64:
        """One hop; ``row`` is the 1-row feature table (needed for the hypothesis scores)."""
        from scipy.special import logsumexp

        # Predict: P-(j) = sum_i Pi_ij P(i)
        log_x_prior = np.log(np.exp(self.log_x_post) @ self.Pi + 1e-300)
        if valid and row is not None:
            L = self.model.hypothesis_log_likelihood(row)[0]
            # Correct: P(j) ~ exp(l_j / kappa) P-(j)
            log_x = log_x_prior + L / self.model.kappa
            self.log_x_post = log_x - logsumexp(log_x)
        else:
            self.log_x_post = log_x_prior - logsumexp(log_x_prior)
        # hypotheses -> classes (sum over each class's hypotheses)
        return np.exp(self.model._class_sum(self.log_x_post[None, :]))[0]


def make_filter(
    model: Any, *, p_stay: float = 0.9, kappa: float = 1.0, kind: str = "auto"
) -> TemporalFilter:
    """The temporal filter for ``model``: the physics recursion for a physics classifier
    (``kind="auto"`` or ``"physics"``), else the HMM forward filter (``"hmm"``, with
    ``p_stay`` and ``kappa``)."""
    is_physics = all(
        hasattr(model, a) for a in ("hypothesis_log_likelihood", "log_prior_", "_class_sum")
    )
    if kind == "physics" and not is_physics:
        raise ValueError(f"{type(model).__name__} has no physics recursion")
    if kind in ("auto", "physics") and is_physics:
        return PhysicsRecursionFilter(model)
    return HmmForwardFilter([str(c) for c in model.classes_], p_stay=p_stay, kappa=kappa)
