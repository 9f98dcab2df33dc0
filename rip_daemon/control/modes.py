"""The mode manager: swing-up pumping or balancing, behind the one controller interface.

The supervisor decides the mode (its state `swinging_up` or `balancing`); this only carries
it out. The balancing observer is linear about the upright and is not run while pumping; at
the catch it is started from the reading and the model-free rate estimates, so the hand-over
is bumpless (no jump in the velocity estimates the LQR acts on).
"""

from __future__ import annotations

from typing import Optional

from rip_daemon.control.observer_lqr import ObserverLqrController
from rip_daemon.control.reference import Setpoint
from rip_daemon.control.swing_up import EnergyPump, SwingObserver


class SwingUpController:
    """Implements `rip_daemon.control.interface.Controller` with an energy pump in front of the
    observer + LQR."""

    def __init__(self, balance: ObserverLqrController, pump: EnergyPump, rates: SwingObserver) -> None:
        self.balance = balance
        self.pump = pump
        self.rates = rates
        self._pumping = False      # this tick's voltage came from the pump
        self._observer_stale = False
        self._commanded = 0.0
        self._rates_u = 0.0        # the voltage the swing observer last predicted with
        self._centre: Optional[float] = None   # where the arm was when the first swing-up began
        self.alpha_dot_hat = 0.0
        self.beta_dot_hat = 0.0
        self.saturated = False

    @property
    def integral(self) -> float:
        return self.balance.integral

    def reset(self, alpha: float, beta: float) -> None:
        self.rates.reset(alpha, beta)
        self.balance.reset(alpha, beta)

    def step(self, alpha: float, beta: float, r: float, enabled: bool = True,
             swinging_up: bool = False, nominal: Optional[Setpoint] = None) -> float:
        rates = self.rates
        rates.correct(alpha, beta)
        if swinging_up:
            if not self._pumping:
                self.pump.start(alpha if self._centre is None else self._centre)
                if self._centre is None:  # later swing-ups (after a fall) pull the arm back here too
                    self._centre = alpha
            self._pumping = self._observer_stale = True
            u = self._commanded = self.pump(alpha, beta, rates.alpha_dot, rates.beta_dot)
            self.alpha_dot_hat, self.beta_dot_hat = rates.alpha_dot, rates.beta_dot
            self.saturated = self.pump.saturated
            return u
        self._pumping = False
        if enabled and self._observer_stale:  # the catch: start the observer where the pendulum is
            self.balance.reset(alpha, beta, rates.alpha_dot, rates.beta_dot)
            self._observer_stale = False
        u = self._commanded = self.balance.step(alpha, beta, r, enabled, nominal=nominal)
        self.alpha_dot_hat, self.beta_dot_hat = self.balance.alpha_dot_hat, self.balance.beta_dot_hat
        self.saturated = self.balance.saturated
        return u

    def applied(self, u: float) -> None:
        """Both estimators advance with what the motor got, less the feedforward the linear and
        nominal models do not contain (a NaN, unknown, counts as the commanded voltage)."""
        if not self._pumping:
            self.balance.applied(u)
        if u != u:
            u = self._commanded
        if self._pumping:  # with an input delay, the balancing law must know what is still on its way
            self.balance.record_input(u - self.pump.feedforward)
        # balancing with the disturbance observer, the law took its estimate off; the nominal model
        # of the swing observer has no disturbance in it, so it gets the estimate back
        self._rates_u = u - (self.pump.feedforward if self._pumping else
                             self.balance.feedforward - self.balance.disturbance_hat)
        self.rates.predict(self._rates_u)

    def propagate(self, missed: int, held_excess: float = 0.0) -> None:
        """The host stalled for `missed` periods: both estimators predict over them under the
        voltage the device held, `held_excess` (a breakaway ramp's) included (the balancing
        observer only while it is the one in use)."""
        if not self._pumping:
            self.balance.propagate(missed, held_excess)
        else:   # the balancing law keeps what is on its way to the motor for the catch (an input delay)
            self.balance.record_held(missed, held_excess)
        for _ in range(max(0, missed)):
            self.rates.predict(self._rates_u + held_excess)
