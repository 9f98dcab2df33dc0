"""Rigs drawn from identify's joint uncertainty (its `covariance`), not from each interval alone.

The recordings pin some combinations of parameters much better than each one (the equations of
motion do not change when every inertia, every friction and Kt/Rm scale together, and the motor
enters only through Kt/Rm and the viscous braking; docs/identification.md), so a parameter can
have a wide interval alone while the combination the motion shows is narrow, and drawing every
parameter inside its own interval independently makes rigs the recordings rule out. A draw here
is the fit vector from the normal with identify's joint covariance (each entry's spread from
the jackknife, their correlation from the information matrix, rip_daemon/identify/intervals.py),
kept inside the bounds the fit searched in (a truncated normal: draws outside are drawn again),
and turned into a plant and effects as the fit's model reads them.
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from furuta import FurutaParameters
from rip_daemon.identify.model import NAMES, Effects, parameters_from


BATCH, BATCHES = 256, 16   # a truncated draw tries up to BATCH x BATCHES vectors, then clips the last


def draw_fit_vector(covariance: Mapping[str, Any], rng: np.random.Generator) -> np.ndarray:
    """One fit vector from N(mean, matrix) truncated to [lower, upper] (by drawing again; clipped
    only if none of BATCH x BATCHES falls inside); ValueError when the coordinates are not this
    model's (a covariance written by another version)."""
    if list(covariance["coordinates"]) != list(NAMES):
        raise ValueError(f"identify's covariance has coordinates {covariance['coordinates']}, not {list(NAMES)}")
    mean = np.asarray(covariance["mean"], dtype=float)
    matrix = np.asarray(covariance["matrix"], dtype=float)
    lower = np.asarray(covariance["lower"], dtype=float)
    upper = np.asarray(covariance["upper"], dtype=float)
    eigenvalues, vectors = np.linalg.eigh(0.5 * (matrix + matrix.T))
    root = vectors * np.sqrt(np.clip(eigenvalues, 0.0, None))   # root @ root.T == matrix (PSD part)
    for _ in range(BATCHES):
        thetas = mean + rng.standard_normal((BATCH, mean.size)) @ root.T
        inside = np.flatnonzero(np.all((thetas >= lower) & (thetas <= upper), axis=1))
        if inside.size:
            return thetas[inside[0]]
    return np.clip(thetas[-1], lower, upper)


def draw_rig(covariance: Mapping[str, Any], given: FurutaParameters,
             rng: np.random.Generator) -> tuple[FurutaParameters, Effects]:
    """A plant (the fitted parameters drawn, the rest `given`'s as they are: the fitted ones already
    carry what an error in them would change) and its effects, jointly drawn."""
    return parameters_from(draw_fit_vector(covariance, rng), given)


__all__ = ["draw_fit_vector", "draw_rig"]
