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
    """Degrees of freedom of each hypothesis's spreads: its class's training runs - 1
    (at least 1; inf for a class without windows: its spreads are priors)."""
    out = np.full(len(owner), np.inf)
    for j, k in enumerate(owner):
        runs = len(np.unique(np.asarray(recording)[y_idx == k]))
        if runs:
            out[j] = max(runs - 1, 1)
    return out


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
