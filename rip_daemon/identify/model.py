"""The model the fit adjusts: the nonlinear plant with the arm's dry friction and the amplifier
deadband, integrated as the sim integrates it (furuta.dynamics, furuta.friction,
furuta.actuator), replaying a recording's voltages from a recorded state.

Only what the motion determines is free. The equations do not change when every inertia,
friction and Kt/Rm scale together, so the pendulum mass is given (weighed; `plant:`), and so are
the back-EMF constant and the resistance: the motion fixes Kt/Rm and the total viscous term
Kt Km / Rm + Br, not Km, Rm and Br apart. What is fitted: arm mass and length, pendulum length and
damping, Kt, Br, the arm's Coulomb friction and the deadband.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Sequence

from furuta import FurutaDynamics, FurutaParameters, rk4_step
from furuta.actuator import amplifier_output
from furuta.friction import JointFriction, apply_friction

FITTED = ("arm_mass", "arm_length", "pendulum_length", "pendulum_damping", "torque_constant", "arm_friction")
EXTRA = ("arm_coulomb", "deadband")  # N m, V
NAMES = FITTED + EXTRA


def parameters_from(theta: Sequence[float], given: FurutaParameters) -> tuple[FurutaParameters, float, float]:
    """(plant, arm Coulomb friction, deadband) from the fit vector (log of the plant's, then the two)."""
    plant = dataclasses.replace(given, **{n: math.exp(v) for n, v in zip(FITTED, theta)})
    return plant, max(theta[len(FITTED)], 0.0), max(theta[len(FITTED) + 1], 0.0)


def theta_from(plant: FurutaParameters, coulomb: float, deadband: float) -> list[float]:
    return [math.log(getattr(plant, n)) for n in FITTED] + [coulomb, deadband]


def simulate_segment(plant: FurutaParameters, coulomb: float, deadband: float, x0: tuple[float, float, float, float],
                     volts: Sequence[float], period_s: float, substeps: int = 4) -> list[tuple[float, float]]:
    """(alpha, beta) at each tick after x0 (len(volts) of them), volts[k] held over tick k."""
    dyn = FurutaDynamics(plant)
    friction = JointFriction(arm_coulomb=coulomb, arm_stiction=coulomb)
    h = period_s / substeps
    f = dyn.derivative
    x = x0
    stuck = (False, False)
    out = []
    for u in volts:
        motor = amplifier_output(u, deadband)
        for _ in range(substeps):
            start = x
            x = rk4_step(f, x, motor, motor, motor, h)
            if coulomb > 0.0:
                x, stuck = apply_friction(x, start, dyn.mass_matrix(x[1]), friction, stuck, h)
            if not all(math.isfinite(v) for v in x):
                return out + [(math.nan, math.nan)] * (len(volts) - len(out))
        out.append((x[0], x[1]))
    return out
