"""95 % intervals for the fit: a linearised delete-one-segment jackknife, segments as clusters.

A replayed segment's residuals are strongly correlated in time (an error in the model moves the
whole replay), so the textbook s^2 (J'J)^-1, which takes every residual as independent, is far
too narrow. The segments are the independent units instead. Each segment's own starting rates
are first profiled out (its Jacobian's global columns made orthogonal to its two rate columns:
what those rates can absorb tells nothing about the plant); then the parameters' change when
segment g is left out is one Gauss-Newton step from the optimum,
    delta_g = (M - J_g' J_g)^-1 J_g' r_g,   M = sum_h J_h' J_h,
and the jackknife covariance is (G - 1) / G sum_g (delta_g - mean)(delta_g - mean)'. Unlike the
plain cluster sandwich (M^-1 sum_g J_g' r_g r_g' J_g M^-1, which this equals to first order)
the leave-one-out information M - J_g' J_g counts the leverage of a segment that alone pins a
parameter down (the CR3 correction), which is where the sandwich was most optimistic. Student's
t on G - 1 degrees of freedom; each parameter takes at least its textbook spread.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np
import scipy.stats


def jackknife_covariance(jac: np.ndarray, residuals: np.ndarray, rows: Sequence[slice], rate_cols: Sequence[slice],
                         n_global: int, dof: int) -> tuple[np.ndarray, float, np.ndarray]:
    """(covariance of the first n_global parameters, the two-sided 95 % quantile to use, the
    textbook covariance s^2 (J'J)^-1 of the same parameters).

    jac: the dense Jacobian at the optimum; rows[g]: segment g's residual rows; rate_cols[g]:
    its own starting-rate columns; dof: residuals minus parameters (for the textbook figure)."""
    parts = []
    for r, c in zip(rows, rate_cols):
        jg, jr = jac[r, :n_global], jac[r, c]
        if jr.size:
            coef, *_ = np.linalg.lstsq(jr, jg, rcond=None)
            jg = jg - jr @ coef
        parts.append((jg, residuals[r]))
    scale = np.sqrt(sum(np.sum(jg * jg, axis=0) for jg, _ in parts))
    scale[scale == 0.0] = 1.0
    parts = [(jg / scale, rg) for jg, rg in parts]
    info = sum(jg.T @ jg for jg, _ in parts)
    textbook = np.linalg.pinv(info, rcond=1e-12) * (float(residuals @ residuals) / max(dof, 1))
    clusters = len(parts)
    if clusters < 2:
        cov = textbook
    else:
        deltas = np.array([np.linalg.pinv(info - jg.T @ jg, rcond=1e-12) @ (jg.T @ rg) for jg, rg in parts])
        centred = deltas - deltas.mean(axis=0)
        cov = (clusters - 1) / clusters * centred.T @ centred
    var = np.maximum(np.diag(cov), np.diag(textbook))
    cov = cov + np.diag(var - np.diag(cov))     # the larger spread on the diagonal
    cov = cov / np.outer(scale, scale)
    quantile = float(scipy.stats.t.ppf(0.975, max(clusters - 1, 1))) if clusters >= 2 else math.inf
    return cov, quantile, textbook / np.outer(scale, scale)


# the share of independent spread every direction of the joint keeps (see joint_covariance)
JOINT_RIDGE = 0.05


def joint_covariance(cov: np.ndarray, textbook: np.ndarray, ridge: float = JOINT_RIDGE) -> np.ndarray:
    """A full-rank joint for drawing: each parameter's spread from `cov` (the jackknife's), their
    correlation from the textbook covariance, shrunk by `ridge` toward independence.

    G segments give the jackknife's covariance a rank of at most G - 1 (fewer than the fit's 13
    parameters), so its correlation would pin combinations only because there were few segments.
    The information matrix J'J says which combinations the replay is sensitive to at every
    residual, and is of full rank wherever the data say anything; the ridge keeps a combination
    the data pin from being drawn as exactly pinned."""
    sd = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    tb_sd = np.sqrt(np.clip(np.diag(textbook), 0.0, None))
    known = tb_sd > 0.0
    corr = np.eye(len(sd))
    corr[np.ix_(known, known)] = textbook[np.ix_(known, known)] / np.outer(tb_sd[known], tb_sd[known])
    corr = (1.0 - ridge) * np.clip(corr, -1.0, 1.0) + ridge * np.eye(len(sd))
    return corr * np.outer(sd, sd)
