"""A hypothesis's predictive density of a window of a run it was not fitted on.

The spreads of a calibrated hypothesis are estimated from its class's training runs, and
windows of one run share its payload, moisture and drivetrain temperature: what a new run
brings is known only up to the spread among those few runs. The predictive density of a new
group's observation, with its variance estimated from ``n`` groups, is a Student t with
``n - 1`` degrees of freedom (Gelman et al., Bayesian Data Analysis, 3.2 and 5.5), of the
same scale matrix as the Gaussian: :func:`student_t_log_density` turns the joint Gaussian
of :func:`~.residual_correlation.joint_log_density` into it, from its Mahalanobis term.
"""

from __future__ import annotations

import numpy as np

from tracksense.classifiers import residual_correlation as rc

__all__ = ["run_degrees_of_freedom", "student_t_log_density"]


def run_degrees_of_freedom(
    owner: np.ndarray, y_idx: np.ndarray, recording: np.ndarray
) -> np.ndarray:
    """Degrees of freedom of the bank's spreads, one value for every hypothesis: the
    fewest training runs of a class - 1, over the classes with at least 2 runs.

    One value, because per-class tails would decide outliers by tail weight alone: at
    equal residuals the class with the fewest runs wins (4 channels at 4 sd, 6 against 26
    degrees of freedom: 0.999). A class of one run estimates no spread between runs, so it
    does not set the tails; without any class of 2 runs (or no ``recording`` column) the
    bank stays Gaussian (inf) rather than Cauchy.
    """
    recording = np.asarray(recording)
    runs = [len(np.unique(recording[y_idx == k])) for k in np.unique(owner)]
    enough = [r - 1 for r in runs if r >= 2]
    return np.full(len(owner), float(min(enough)) if enough else np.inf)


def student_t_log_density(
    Z: np.ndarray, S: np.ndarray, R: np.ndarray, kind: np.ndarray, dof: np.ndarray
) -> np.ndarray:
    """Multivariate Student-t log-density of the standardised residuals, (n, n_hyp), with
    the Gaussian's scale (``D R D``) and ``dof[h]`` degrees of freedom per hypothesis (inf:
    the Gaussian itself). Unobserved channels are marginalised as in the Gaussian."""
    from scipy.special import gammaln

    gauss = rc.joint_log_density(Z, S, R, kind)
    dof = np.asarray(dof, dtype=float)
    if not np.isfinite(dof).any():
        return gauss
    obs = np.isfinite(Z) & np.isfinite(S)
    at_zero = rc.joint_log_density(np.where(obs, 0.0, np.nan), S, R, kind)
    q = np.maximum(-2.0 * (gauss - at_zero), 0.0)  # Mahalanobis term
    d = obs.sum(axis=2).astype(float)
    nu = np.where(np.isfinite(dof), dof, 1.0)[None, :]
    t = (
        at_zero + 0.5 * d * np.log(2.0 * np.pi)
        + gammaln(0.5 * (nu + d)) - gammaln(0.5 * nu) - 0.5 * d * np.log(nu * np.pi)
        - 0.5 * (nu + d) * np.log1p(q / nu)
    )  # fmt: skip
    return np.where(np.isfinite(dof)[None, :], t, gauss)
