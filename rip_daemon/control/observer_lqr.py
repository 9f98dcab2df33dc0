"""The per-tick control law: reduced-order observer + LQR + saturation, in plain floats.

    x_hat = [alpha, beta, eta + L_d y],  u = sat(-K (x_hat - [r, 0, 0, 0]))     (step)
    eta  <- Phi eta + Gamma_y y + Gamma_u u_applied                            (applied)

u_applied is the voltage the driver says the motor really got, so clipping inside a driver (an
AO range, a supply below the limit) does not corrupt the velocity estimates.

Optional (`controller.integral`, `controller.compensation`): u also subtracts K_i z, z the
integral of (alpha - r), which holds while the output saturates and along a planned move, and
restarts at 0 each time balancing engages (so engaging is bumpless); and a feedforward against the deadband and the
arm's Coulomb friction is added before saturation, and taken off again before the observer
integrates the applied voltage. The friction's direction is taken from the arm rate predicted
half a period ahead by the model, so it turns when the arm is about to reverse, not a tick or
two after the estimate has. With `compensation.disturbance_pole` the observer has a third
state, d, the voltage disturbance at the plant input, and u subtracts its estimate (restarted
at 0 on each engagement); with `compensation.adapt_rate` each tick's estimate (from a tick that
did not saturate) also teaches the feedforward its friction and deadband amplitudes
(rip_daemon/control/compensation.py), which restart from the config's on each engagement.

With `controller.input_delay_s` the law also keeps the last m inputs (the linear part of what
the motor got, oldest first) and subtracts K_past . past; the observer advances with the input in
effect over each part of the period (u[k-n] and, with a fraction of a period, u[k-n-1]).

No I/O, no clock, no allocation per tick beyond Python's float objects: the coefficients are
unpacked into attributes once, which in CPython is several times cheaper than small numpy
matrix products (benchmarks/controller_step.py measures both).
"""

from __future__ import annotations

import math
from typing import Optional

from hal.base import clamp_voltage
from rip_daemon.config import CompensationConfig
from rip_daemon.control.compensation import Compensation
from rip_daemon.control.design import Design
from rip_daemon.control.reference import Setpoint
from rip_daemon.control.stall_predictor import StallPredictor


SWITCH_LEAD_PERIODS = 0.5  # how far ahead the friction's direction is predicted: the middle of the
#                            period the voltage is held over (benchmarks/friction_compensation.py
#                            compares 0 to 3 periods)


def _along_move(nominal: Optional[Setpoint]) -> bool:
    """A planned move is under way: its nominal state or voltage is not rest (after its last row
    the reference gives exactly the rest Setpoint(target))."""
    return nominal is not None and (nominal.beta != 0.0 or nominal.alpha_dot != 0.0 or nominal.beta_dot != 0.0
                                    or nominal.u != 0.0)


class ObserverLqrController:
    """Discrete reduced-order observer feeding the LQR law, saturated at `voltage_limit`.

    Implements `rip_daemon.control.interface.Controller`.
    """

    def __init__(self, design: Design, voltage_limit: float,
                 compensation: CompensationConfig | None = None) -> None:
        k = design.K.ravel()
        self._k1, self._k2, self._k3, self._k4 = (float(v) for v in k)
        l_d, phi, g_y, g_u = design.observer_in_use()
        (self._l11, self._l12), (self._l21, self._l22) = l_d[:2].tolist()
        (self._p11, self._p12), (self._p21, self._p22) = phi[:2, :2].tolist()
        (self._g11, self._g12), (self._g21, self._g22) = g_y[:2].tolist()
        self._h1, self._h2 = (float(v) for v in g_u.ravel()[:2])
        self._disturbance = design.disturbance is not None
        if self._disturbance:  # the third row and column: d, and how it couples to the rates
            self._l31, self._l32 = (float(v) for v in l_d[2])
            self._p13, self._p23 = float(phi[0, 2]), float(phi[1, 2])
            self._p31, self._p32, self._p33 = (float(v) for v in phi[2])
            self._g31, self._g32 = (float(v) for v in g_y[2])
            self._h3 = float(g_u.ravel()[2])
        delay = design.delay
        self._past: list[float] = [0.0] * (delay.past if delay is not None else 0)  # u[k-m] .. u[k-1]
        if delay is not None:
            self._k_past = [float(v) for v in delay.K_past]
            self._now_at = delay.now_index        # None: this tick's u
            self._before_at = delay.before_index  # None: no fraction of a period
            now, before = delay.Gamma_now.ravel(), delay.Gamma_before.ravel()
            self._h_now = [float(v) for v in now]
            self._h_before = [float(v) for v in before]
        self._limit = float(voltage_limit)
        self._ki = float(design.K_i)
        self._dt = float(design.period_s)
        # the arm row of the linear model, for the rate half a period ahead
        self._a31, self._a32, self._a33, self._a34 = (float(v) for v in design.A[2])
        self._b3 = float(design.B[2, 0])
        self._predictor = StallPredictor(design)
        self._u_model = 0.0  # the last voltage the observer integrated (less the feedforward)
        self._d_raw = 0.0    # the last tick's raw disturbance estimate (step), for propagate
        self.switch_lead = SWITCH_LEAD_PERIODS * self._dt
        self._z = 0.0       # integral of (alpha - r) while balancing
        self._was_enabled = False
        self._compensate = Compensation(compensation) if compensation is not None else None
        self._feedforward = 0.0  # this tick's compensation, taken off before the observer
        self._eta1 = 0.0
        self._eta2 = 0.0
        self._eta3 = 0.0
        self._alpha = 0.0   # this tick's reading, kept for `applied`
        self._beta = 0.0
        self._u = 0.0       # this tick's voltage as commanded
        self.alpha_dot_hat = 0.0
        self.beta_dot_hat = 0.0
        self.disturbance_hat = 0.0  # V: the estimated input disturbance (0 without the observer of it)
        self.saturated = False

    @property
    def integral(self) -> float:
        """z, the integral of (alpha - r) over the ticks it has counted (rad s)."""
        return self._z

    @property
    def feedforward(self) -> float:
        """This tick's compensation voltage (V), part of the output but not of the linear model."""
        return self._feedforward

    def reset(self, alpha: float, beta: float, alpha_dot: float = 0.0, beta_dot: float = 0.0) -> None:
        """Start the observer at the measurement y with these velocity estimates (default 0), and
        the integral and the disturbance estimate afresh (a catch after a fall is a new engagement)."""
        self._z = 0.0
        self._was_enabled = False
        self._eta1 = alpha_dot - (self._l11 * alpha + self._l12 * beta)
        self._eta2 = beta_dot - (self._l21 * alpha + self._l22 * beta)
        if self._disturbance:
            self._eta3 = -(self._l31 * alpha + self._l32 * beta)
        self.alpha_dot_hat = alpha_dot
        self.beta_dot_hat = beta_dot
        self.disturbance_hat = 0.0
        self.saturated = False
        if self._compensate is not None:
            self._compensate.restart()

    def step(self, alpha: float, beta: float, r: float, enabled: bool = True,
             swinging_up: bool = False, nominal: Optional[Setpoint] = None) -> float:
        """One tick: estimate the velocities and compute the saturated voltage.

        With `enabled` false the output is 0 V but the observer keeps tracking the plant, so
        the estimates are already converged when balancing engages. This law cannot pump:
        asked to swing up (`swinging_up`), it outputs 0 V (`SwingUpController` can). Along a
        shaped move `nominal` is the planned state and voltage: u = u_n - K (x_hat - x_n).
        """
        enabled = enabled and not swinging_up
        ad_hat = self._eta1 + self._l11 * alpha + self._l12 * beta
        bd_hat = self._eta2 + self._l21 * alpha + self._l22 * beta
        if enabled:
            if not self._was_enabled:
                self._z = 0.0
                if self._disturbance:  # bumpless: the estimate starts at 0 with the engagement
                    self._eta3 = -(self._l31 * alpha + self._l32 * beta)
                if self._compensate is not None:  # and the learnt friction from the config's
                    self._compensate.restart()
            if nominal is None:
                u_law = -(self._k1 * (alpha - r) + self._k2 * beta + self._k3 * ad_hat + self._k4 * bd_hat) \
                    - self._ki * self._z
            else:
                u_law = nominal.u - (self._k1 * (alpha - r) + self._k2 * (beta - nominal.beta)
                                     + self._k3 * (ad_hat - nominal.alpha_dot)
                                     + self._k4 * (bd_hat - nominal.beta_dot)) - self._ki * self._z
            if self._past:  # the voltages still on their way to the motor (about the nominal's)
                ref = 0.0 if nominal is None else nominal.u
                u_law -= sum(k * (p - ref) for k, p in zip(self._k_past, self._past))
            if self._compensate is not None:
                # the arm rate half a period on, with the law's voltage as the net input
                ahead = ad_hat + self.switch_lead * (self._a31 * alpha + self._a32 * beta + self._a33 * ad_hat
                                                     + self._a34 * bd_hat + self._b3 * u_law)
                if self._disturbance:
                    d_hat = self._eta3 + self._l31 * alpha + self._l32 * beta
                    d_hat = max(-self._limit, min(self._limit, d_hat)) if math.isfinite(d_hat) else 0.0
                    self.disturbance_hat = d_hat
                    if not self.saturated:  # what last tick's terms left (a clipped tick says less)
                        self._compensate.learn(d_hat, self._dt)
                    u_law -= d_hat
                u_raw = self._compensate(u_law, ahead)
            else:
                u_raw = u_law
            u = clamp_voltage(u_raw, self._limit)
            self.saturated = u != u_raw
            self._feedforward = u_raw - u_law
            # anti-windup: the integral holds while the output saturates, and along a planned move
            # (from the pendulum's lead to the end of its tail), whose tracking error is the plan's
            # mismatch with the rig, not the steady friction the integral is there for: wound up
            # over a 2 pi move it takes seconds to unwind and the arm sits off its end meanwhile
            if not self.saturated and not _along_move(nominal):
                self._z += (alpha - r) * self._dt
        else:
            u = 0.0
            self.saturated = False
            self._feedforward = 0.0
            self.disturbance_hat = 0.0  # nothing is taken off a 0 V output (the swing observer reads this)
        self._was_enabled = enabled
        # this tick's raw disturbance estimate, after an engagement's reset and before applied()
        # steps eta3: what a stall carries over
        self._d_raw = self._eta3 + self._l31 * alpha + self._l32 * beta if self._disturbance else 0.0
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
        u -= self._feedforward
        self._u_model = u
        if self._past:
            self._applied_delayed(u)
            return
        e1, e2, alpha, beta = self._eta1, self._eta2, self._alpha, self._beta
        self._eta1 = self._p11 * e1 + self._p12 * e2 + self._g11 * alpha + self._g12 * beta + self._h1 * u
        self._eta2 = self._p21 * e1 + self._p22 * e2 + self._g21 * alpha + self._g22 * beta + self._h2 * u
        if self._disturbance:
            e3 = self._eta3
            self._eta1 += self._p13 * e3
            self._eta2 += self._p23 * e3
            self._eta3 = (self._p31 * e1 + self._p32 * e2 + self._p33 * e3 + self._g31 * alpha + self._g32 * beta
                          + self._h3 * u)

    def record_input(self, u: float) -> None:
        """Keep a voltage the motor got while this law was not running (the pump's), so the past
        inputs are right at the catch; the observer is not advanced."""
        if self._past:
            self._past.pop(0)
            self._past.append(u)

    def _applied_delayed(self, u: float) -> None:
        """`applied` with an input delay: the observer driven by u[k-n] (and u[k-n-1] over the first
        fraction of the period), then u joins the past inputs."""
        past = self._past
        u_now = u if self._now_at is None else past[self._now_at]
        u_before = past[self._before_at] if self._before_at is not None else 0.0
        e = (self._eta1, self._eta2, self._eta3)
        alpha, beta = self._alpha, self._beta
        h, hb = self._h_now, self._h_before
        self._eta1 = (self._p11 * e[0] + self._p12 * e[1] + self._g11 * alpha + self._g12 * beta
                      + h[0] * u_now + hb[0] * u_before)
        self._eta2 = (self._p21 * e[0] + self._p22 * e[1] + self._g21 * alpha + self._g22 * beta
                      + h[1] * u_now + hb[1] * u_before)
        if self._disturbance:
            self._eta1 += self._p13 * e[2]
            self._eta2 += self._p23 * e[2]
            self._eta3 = (self._p31 * e[0] + self._p32 * e[1] + self._p33 * e[2] + self._g31 * alpha
                          + self._g32 * beta + h[2] * u_now + hb[2] * u_before)
        past.pop(0)
        past.append(u)

    def propagate(self, missed: int, held_excess: float = 0.0) -> None:
        """The host stalled: `missed` periods passed without a tick. Carry the estimate over them
        with the voltage the device held, so the next reading corrects a prediction of now rather
        than of one period after the last tick (stepping once). `held_excess` (V): what the held
        write had beyond the voltage applied() was given (a breakaway ramp's: held for the whole
        stall, stiction cannot be assumed to take it)."""
        if missed <= 0:
            return
        # the estimate at the last tick, as step() made it before applied() stepped eta, and the voltage
        x = (self._alpha, self._beta, self.alpha_dot_hat, self.beta_dot_hat)
        eta = self._predictor.eta_after(x, self._d_raw, self._u_model + held_excess, missed + 1)
        self._eta1, self._eta2 = eta[0], eta[1]
        if self._disturbance:
            self._eta3 = eta[2]
        self.record_held(missed, held_excess)

    def record_held(self, missed: int, held_excess: float = 0.0) -> None:
        """With an input delay: each missed period the device held the last voltage, so it joins
        the past inputs once a period (the prediction above takes it as acting from the stall's
        start: exact once the stall outlasts the delay, a period or two)."""
        if self._past and missed > 0:
            held = self._past[-1] + held_excess
            self._past[:] = (self._past + [held] * missed)[-len(self._past):]
