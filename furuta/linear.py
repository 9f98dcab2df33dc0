"""Plant parameters -> the linearised model x' = A x + B u, y = C x (paper Eq. 12-13, 38).

The closed forms are the Jacobian of `furuta.dynamics.FurutaDynamics` at the upright equilibrium
(tests/test_model_and_design.py checks that numerically); docs/model.md derives them.
"""

from __future__ import annotations

import numpy as np

from furuta.parameters import FurutaParameters

C_MATRIX = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]])


def linearise(p: FurutaParameters) -> tuple[np.ndarray, np.ndarray]:
    """A (4x4) and B (4x1) at the upright equilibrium, from the closed forms under Eq. (13)."""
    m1, m2, l1, l2 = p.arm_mass, p.pendulum_mass, p.arm_length, p.pendulum_length
    g, br, bp = p.gravity, p.arm_friction, p.pendulum_damping
    kt, km, rm = p.torque_constant, p.back_emf_constant, p.armature_resistance
    den = 4.0 * m1 + 3.0 * m2
    electrical = kt * km + br * rm
    a = np.zeros((4, 4))
    a[0, 2] = a[1, 3] = 1.0
    a[2, 1] = -9.0 * m2 * g / (l1 * den)
    a[2, 2] = -12.0 * electrical / (l1 * l1 * rm * den)
    a[2, 3] = 18.0 * bp / (l1 * l2 * den)
    a[3, 1] = 6.0 * g * (m1 + 3.0 * m2) / (l2 * den)
    a[3, 2] = 18.0 * electrical / (l1 * l2 * rm * den)
    a[3, 3] = -12.0 * bp * (m1 + 3.0 * m2) / (l2 * l2 * m2 * den)
    b = np.zeros((4, 1))
    b[2, 0] = 12.0 * kt / (l1 * l1 * rm * den)
    b[3, 0] = -18.0 * kt / (rm * l1 * l2 * den)
    return a, b


class ModelError(ValueError):
    """These parameters give no usable linear model (a division by zero, an overflow, a NaN)."""


def checked_linearise(p: FurutaParameters) -> tuple[np.ndarray, np.ndarray]:
    """`linearise`, refusing parameters whose A or B is not finite."""
    with np.errstate(all="ignore"):
        try:
            a, b = linearise(p)
        except (ZeroDivisionError, OverflowError):
            raise ModelError("these parameters give no finite linear model") from None
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise ModelError("these parameters give no finite linear model")
    return a, b
