"""Can the motor pump the pendulum to the upright at all? Bang-bang pumping at the voltage
limit on the nominal nonlinear model, the most energy any law can add each swing, from hanging.

With Table 1's pendulum damping (5e-4 N m s/rad) the damping loss per swing catches up with
what +/-10 V can add well below the upright energy; `design` reports the fraction reached so a
config that cannot swing up says so before it is run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

from furuta import FurutaDynamics, FurutaParameters, rk4_step

_START_OFFSET_RAD = 0.01   # a hanging pendulum a hair off the bottom, so the pumping has a sign
_SUBSTEPS = 4


@dataclass(frozen=True)
class Reach:
    """The most of the upright energy bang-bang pumping reached, and when it first got there."""

    fraction: float            # (E - E_hanging) / (E_upright - E_hanging), at most over the run
    reached_upright_s: Optional[float]  # first time the fraction reached 1, None if never
    voltage: float
    horizon_s: float

    @property
    def reachable(self) -> bool:
        return self.reached_upright_s is not None


def bang_bang_reach(plant: FurutaParameters, voltage: float, period_s: float,
                    horizon_s: float = 10.0) -> Reach:
    """Pump u = -voltage * sign(beta' cos beta), held each period, from hanging at rest."""
    model = FurutaDynamics(plant)
    x = (0.0, math.pi - _START_OFFSET_RAD, 0.0, 0.0)
    h = period_s / _SUBSTEPS
    best = 0.0
    for k in range(int(round(horizon_s / period_s))):
        fraction = (model.pendulum_energy(x[1], x[3]) + 2.0) / 2.0
        best = max(best, fraction)
        if fraction >= 1.0:
            return Reach(1.0, k * period_s, voltage, horizon_s)
        direction = x[3] * math.cos(x[1])
        u = -voltage if direction > 0.0 else voltage if direction < 0.0 else voltage
        for _ in range(_SUBSTEPS):
            x = rk4_step(model.derivative, x, u, u, u, h)
    return Reach(best, None, voltage, horizon_s)
