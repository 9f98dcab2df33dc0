"""Rigs drawn from identify's joint uncertainty (its `covariance`), not from each interval alone.

The recordings pin some parameters only in combination: the torque constant with the viscous
braking, the arm's inertia with the motor's gain, the deadband with the Coulomb friction. Each of
those has a wide interval on its own while the combination the motion shows is narrow, so drawing
every parameter independently inside its interval makes rigs the recordings rule out (on one
benchmark rig every such draw failed). A draw here is the fit vector from the normal with the
fit's covariance (scaled so that each entry's 95 % is its interval), held inside the bounds the
fit searched in, and turned into a plant and effects as the fit's model reads them.
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from furuta import FurutaParameters
from rip_daemon.identify.model import NAMES, Effects, parameters_from


def draw_fit_vector(covariance: Mapping[str, Any], rng: np.random.Generator) -> np.ndarray:
    """One fit vector from N(mean, matrix), clipped to [lower, upper]; ValueError when the
    coordinates are not this model's (a covariance written by another version)."""
    if list(covariance["coordinates"]) != list(NAMES):
        raise ValueError(f"identify's covariance has coordinates {covariance['coordinates']}, not {list(NAMES)}")
    mean = np.asarray(covariance["mean"], dtype=float)
    matrix = np.asarray(covariance["matrix"], dtype=float)
    eigenvalues, vectors = np.linalg.eigh(0.5 * (matrix + matrix.T))
    root = vectors * np.sqrt(np.clip(eigenvalues, 0.0, None))   # root @ root.T == matrix (PSD part)
    theta = mean + root @ rng.standard_normal(mean.size)
    return np.clip(theta, np.asarray(covariance["lower"], dtype=float), np.asarray(covariance["upper"], dtype=float))


def draw_rig(covariance: Mapping[str, Any], given: FurutaParameters,
             rng: np.random.Generator) -> tuple[FurutaParameters, Effects]:
    """A plant (the fitted parameters drawn, the rest `given`'s) and its effects, jointly drawn."""
    return parameters_from(draw_fit_vector(covariance, rng), given)


__all__ = ["draw_fit_vector", "draw_rig"]
