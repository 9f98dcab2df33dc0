"""The per-tick control law: reduced-order observer + LQR + saturation, in plain floats.

    x_hat = [alpha, beta, eta + L_d y],  u = sat(-K (x_hat - [r, 0, 0, 0]))     (step)
    eta  <- Phi eta + Gamma_y y + Gamma_u u_applied                            (applied)

u_applied is the voltage the driver says the motor really got, so clipping inside a driver (an
AO range, a supply below the limit) does not corrupt the velocity estimates.

No I/O, no clock, no allocation per tick beyond Python's float objects: the coefficients are
unpacked into attributes once, which in CPython is several times cheaper than small numpy
matrix products (benchmarks/controller_step.py measures both).
"""

from __future__ import annotations

import math

from hal.base import clamp_voltage
from rip_daemon.control.design import Design


class ObserverLqrController:
    """Discrete reduced-order observer feeding the LQR law, saturated at `voltage_limit`.

    Implements `rip_daemon.control.interface.Controller`.
    """

    def __init__(self, design: Design, voltage_limit: float) -> None:
        k = design.K.ravel()
        self._k1, self._k2, self._k3, self._k4 = (float(v) for v in k)
        (self._l11, self._l12), (self._l21, self._l22) = design.L_d.tolist()
        (self._p11, self._p12), (self._p21, self._p22) = design.Phi.tolist()
        (self._g11, self._g12), (self._g21, self._g22) = design.Gamma_y.tolist()
        self._h1, self._h2 = (float(v) for v in design.Gamma_u.ravel())
        self._limit = float(voltage_limit)
        self._eta1 = 0.0
        self._eta2 = 0.0
        self._alpha = 0.0   # this tick's reading, kept for `applied`
        self._beta = 0.0
        self._u = 0.0       # this tick's voltage as commanded
        self.alpha_dot_hat = 0.0
        self.beta_dot_hat = 0.0
        self.saturated = False

    def reset(self, alpha: float, beta: float) -> None:
        """Start the observer with zero velocity estimates at the measurement y."""
        self._eta1 = -(self._l11 * alpha + self._l12 * beta)
        self._eta2 = -(self._l21 * alpha + self._l22 * beta)
        self.alpha_dot_hat = 0.0
        self.beta_dot_hat = 0.0
        self.saturated = False

    def step(self, alpha: float, beta: float, r: float, enabled: bool = True) -> float:
        """One tick: estimate the velocities and compute the saturated voltage.

        With `enabled` false the output is 0 V but the observer keeps tracking the plant, so
        the estimates are already converged when balancing engages.
        """
        ad_hat = self._eta1 + self._l11 * alpha + self._l12 * beta
        bd_hat = self._eta2 + self._l21 * alpha + self._l22 * beta
        if enabled:
            u_raw = -(self._k1 * (alpha - r) + self._k2 * beta + self._k3 * ad_hat + self._k4 * bd_hat)
            u = clamp_voltage(u_raw, self._limit)
            self.saturated = u != u_raw
        else:
            u = 0.0
            self.saturated = False
        self._alpha, self._beta, self._u = alpha, beta, u
        self.alpha_dot_hat = ad_hat
        self.beta_dot_hat = bd_hat
        return u

    def applied(self, u: float) -> None:
        """Advance the observer with the voltage the motor really got this tick.

        When the driver could not say (NaN), the commanded voltage is the best guess there is.
        """
        if not math.isfinite(u):
            u = self._u
        e1, e2, alpha, beta = self._eta1, self._eta2, self._alpha, self._beta
        self._eta1 = self._p11 * e1 + self._p12 * e2 + self._g11 * alpha + self._g12 * beta + self._h1 * u
        self._eta2 = self._p21 * e1 + self._p22 * e2 + self._g21 * alpha + self._g22 * beta + self._h2 * u
