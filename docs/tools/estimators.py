"""Velocity estimators that differentiate the measurement, driving the same LQR law as the observer.

Each class implements the loop's `rip_daemon.control.interface.Controller`:
`step(alpha, beta, r, enabled) -> u`, `reset(alpha, beta)`, and the attributes
`alpha_dot_hat`, `beta_dot_hat`, `saturated`; `run_simulation(controller_factory=...)` runs it. They only replace how the two velocities are
obtained; K, u = -K (x_hat - [r, 0, 0, 0]) and the saturation are the project's own.

- `BackwardDifferenceLqrController`: x_dot_hat[k] = (y[k] - y[k-1]) / T.
- `FilteredDifferenceLqrController`: the backward difference through a first-order low-pass
  1 / (s / wc + 1), discretised either
  * "matched" (default): the backward difference is exactly the mean slope of y over
    (t[k-1], t[k]]; holding that value over the interval and solving the filter's ODE exactly
    gives v[k] = a v[k-1] + (1 - a) d[k], a = exp(-wc T) (the pole maps to z = exp(-wc T),
    unit DC gain, no extra delay), or
  * "tustin": the bilinear transform prewarped at wc, so the discrete -3 dB point is exactly at
    the cut-off; v[k] = (c (d[k] + d[k-1]) - (c - 1) v[k-1]) / (c + 1), c = tan(wc T / 2).
"""

from __future__ import annotations

import math
from typing import Literal

from hal.base import clamp_voltage
from rip_daemon.control.design import Design

Discretisation = Literal["matched", "tustin"]


class _DifferenceLqrBase:
    """The LQR law and saturation of `ObserverLqrController`, with velocities from `_velocities`."""

    def __init__(self, design: Design, voltage_limit: float) -> None:
        """Unpack K and the period from the design, as the observer controller does."""
        self._k1, self._k2, self._k3, self._k4 = (float(v) for v in design.K.ravel())
        self._limit = float(voltage_limit)
        self._period = float(design.period_s)
        self._prev: tuple[float, float] | None = None
        self.alpha_dot_hat = 0.0
        self.beta_dot_hat = 0.0
        self.saturated = False

    def reset(self, alpha: float, beta: float) -> None:
        """Start from rest at the measurement y (the next difference is taken from here)."""
        self._prev = (alpha, beta)
        self.alpha_dot_hat = 0.0
        self.beta_dot_hat = 0.0
        self.saturated = False
        self._reset_filter()

    def step(self, alpha: float, beta: float, r: float, enabled: bool = True,
             swinging_up: bool = False) -> float:
        """One tick: difference the measurement, then u = sat(-K (x_hat - [r, 0, 0, 0])) (it cannot pump)."""
        enabled = enabled and not swinging_up
        if self._prev is None:
            self.reset(alpha, beta)
        pa, pb = self._prev  # type: ignore[misc]
        ad_hat, bd_hat = self._velocities((alpha - pa) / self._period, (beta - pb) / self._period)
        self._prev = (alpha, beta)
        if enabled:
            u_raw = -(self._k1 * (alpha - r) + self._k2 * beta + self._k3 * ad_hat + self._k4 * bd_hat)
            u = clamp_voltage(u_raw, self._limit)
            self.saturated = u != u_raw
        else:
            u = 0.0
            self.saturated = False
        self.alpha_dot_hat = ad_hat
        self.beta_dot_hat = bd_hat
        return u

    def applied(self, u: float) -> None:
        """A differentiator needs no model of the input: nothing to advance."""

    def _velocities(self, da: float, db: float) -> tuple[float, float]:
        """Turn this tick's backward differences into the velocity estimates."""
        raise NotImplementedError

    def _reset_filter(self) -> None:
        """Clear any filter state."""


class BackwardDifferenceLqrController(_DifferenceLqrBase):
    """Velocities by backward differences of the encoder readings, no filtering."""

    def _velocities(self, da: float, db: float) -> tuple[float, float]:
        """The raw differences are the estimates."""
        return da, db


class FilteredDifferenceLqrController(_DifferenceLqrBase):
    """Backward differences through a first-order low-pass at `cutoff_hz`."""

    def __init__(self, design: Design, voltage_limit: float, cutoff_hz: float = 50.0,
                 discretisation: Discretisation = "matched") -> None:
        """Build the filter coefficients for the loop period of `design`."""
        super().__init__(design, voltage_limit)
        if cutoff_hz <= 0.0:
            raise ValueError("cutoff_hz must be positive")
        wc_t = 2.0 * math.pi * cutoff_hz * self._period
        if discretisation == "matched":
            a = math.exp(-wc_t)
            # v[k] = a v[k-1] + b0 d[k] + b1 d[k-1]
            self._a, self._b0, self._b1 = a, 1.0 - a, 0.0
        elif discretisation == "tustin":
            if wc_t >= math.pi:
                raise ValueError("cutoff_hz must be below the Nyquist frequency for the Tustin form")
            c = math.tan(0.5 * wc_t)
            self._a, self._b0, self._b1 = -(c - 1.0) / (c + 1.0), c / (c + 1.0), c / (c + 1.0)
        else:
            raise ValueError(f"unknown discretisation {discretisation!r}")
        self.cutoff_hz = float(cutoff_hz)
        self.discretisation = discretisation
        self._reset_filter()

    def _reset_filter(self) -> None:
        """Filter outputs and last inputs at zero (the pendulum at rest)."""
        self._va = self._vb = 0.0
        self._da = self._db = 0.0

    def _velocities(self, da: float, db: float) -> tuple[float, float]:
        """One step of the discrete low-pass on each difference."""
        a, b0, b1 = self._a, self._b0, self._b1
        self._va = a * self._va + b0 * da + b1 * self._da
        self._vb = a * self._vb + b0 * db + b1 * self._db
        self._da, self._db = da, db
        return self._va, self._vb
