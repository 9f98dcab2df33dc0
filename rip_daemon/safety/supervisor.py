"""The safety state machine: when the motor may be driven, and why it may not.

waiting_upright --(|beta| < engage_angle, held nearly still for engage_hold)--> balancing
balancing --(fall)--> fault --(fall_holdoff)--> waiting_upright
balancing --(arm limit, frozen encoder)--> fault (latched)
any --(bad reading, driver error, overrun burst)--> fault (latched)
any --(stop)--> stopped
Outside `balancing` the loop writes 0 V, in the very tick the state changes.
"""

from __future__ import annotations

import math
from typing import Callable, Optional

from rip_daemon.config import LimitsConfig

WAITING = "waiting_upright"
BALANCING = "balancing"
FAULT = "fault"
STOPPED = "stopped"
STATES = (WAITING, BALANCING, FAULT, STOPPED)

_RATE_FILTER_S = 0.05  # time constant of the "held still" rate estimate


class Supervisor:
    """Checks every reading and decides the state; the only place safety rules live."""

    def __init__(self, limits: LimitsConfig, period_s: float, *, engage_at_once: bool = False,
                 on_change: Callable[[str, str, str], None] | None = None) -> None:
        self.limits = limits
        self.period_s = period_s
        self.engage_hold = 0.0 if engage_at_once else limits.engage_hold
        self.state = WAITING
        self.fault_reason: Optional[str] = None   # the latest fault, kept for `status`
        self.first_fault: Optional[str] = None    # the first fault of the run
        self.latched = False
        self.falls = 0
        self.engaged_at: Optional[float] = None   # reference time origin
        self._on_change = on_change
        self._prev: tuple[float, float] | None = None
        self._rate_a = 0.0
        self._rate_b = 0.0
        self._upright_since: Optional[float] = None
        self._fault_until = 0.0
        self._beta_still_since = 0.0
        self._alpha_still_since = 0.0

    # ----- per tick --------------------------------------------------------------------
    def observe(self, t: float, alpha: float, beta: float, u_applied: float) -> str:
        """Check this tick's reading (u_applied: the voltage on the motor until now)."""
        if self.state == STOPPED:
            return self.state
        if not (math.isfinite(alpha) and math.isfinite(beta)):
            return self.fault(t, f"implausible reading: alpha={alpha}, beta={beta} (not a number)")
        prev = self._prev
        self._prev = (alpha, beta)
        if prev is not None:
            da = alpha - prev[0]
            db = math.remainder(beta - prev[1], 2.0 * math.pi)  # beta wraps at +/-pi when hanging
            jump = self.limits.max_jump
            if abs(da) > jump or abs(db) > jump:
                return self.fault(t, f"implausible reading: angle jumped by {max(abs(da), abs(db)):.3f} rad "
                                     f"in one tick (limit {jump:g} rad)")
            self._update_still(da, db)
            frozen = self._frozen(t, da, db, u_applied) if self.state == BALANCING else None
            if frozen is not None:
                return self.fault(t, frozen)
        if self.state == FAULT:
            if not self.latched and t >= self._fault_until:
                self._change(WAITING, "fall hold-off over")
                self._upright_since = None
            return self.state
        if self.state == WAITING:
            if self._may_engage(t, alpha, beta):
                self.engaged_at = t
                self._beta_still_since = self._alpha_still_since = t
                self._change(BALANCING, f"pendulum upright (beta={beta:.3f} rad)")
            return self.state
        # balancing
        if abs(beta) > self.limits.pendulum_angle:
            self.falls += 1
            return self.fault(t, f"fall: |beta| = {abs(beta):.3f} rad > limits.pendulum_angle "
                                 f"{self.limits.pendulum_angle:g}", latch=False)
        if abs(alpha) > self.limits.arm_angle:
            return self.fault(t, f"arm limit: |alpha| = {abs(alpha):.3f} rad > limits.arm_angle "
                                 f"{self.limits.arm_angle:g}")
        return self.state

    def fault(self, t: float, reason: str, latch: bool = True) -> str:
        """Enter `fault` (0 V from this tick on); a latched fault lasts until stop."""
        if self.state == STOPPED or self.latched:
            return self.state  # a latched fault keeps its first reason
        self.fault_reason = reason
        if self.first_fault is None:
            self.first_fault = reason
        self.latched = self.latched or latch
        self._fault_until = t + self.limits.fall_holdoff
        self.engaged_at = None
        self._change(FAULT, reason)
        return self.state

    def stop(self, reason: str = "stop requested") -> None:
        """Enter `stopped`; nothing leaves it."""
        if self.state != STOPPED:
            self._change(STOPPED, reason)

    # ----- helpers ---------------------------------------------------------------------
    def _may_engage(self, t: float, alpha: float, beta: float) -> bool:
        lim = self.limits
        upright = abs(beta) < lim.engage_angle and abs(alpha) < lim.arm_angle
        still = max(abs(self._rate_a), abs(self._rate_b)) < lim.engage_still_rate
        if self.engage_hold == 0.0:
            return upright
        if not (upright and still):
            self._upright_since = None
            return False
        if self._upright_since is None:
            self._upright_since = t
        return t - self._upright_since >= self.engage_hold - 1e-9

    def _update_still(self, da: float, db: float) -> None:
        w = self.period_s / (_RATE_FILTER_S + self.period_s)
        self._rate_a += w * (da / self.period_s - self._rate_a)
        self._rate_b += w * (db / self.period_s - self._rate_b)

    def _frozen(self, t: float, da: float, db: float, u_applied: float) -> Optional[str]:
        """A reason when an encoder has stopped counting, else None.

        An upright pendulum is unstable, so its count cannot stay the same for long while it
        is balanced; the arm count cannot stay the same while a large voltage drives the motor.
        """
        lim = self.limits
        # The window runs while a voltage is applied: only a simulation started exactly at the
        # equilibrium with exactly 0 V stays that still, and then nothing is being driven blind.
        if db != 0.0 or u_applied == 0.0:
            self._beta_still_since = t
        if da != 0.0 or abs(u_applied) < lim.frozen_voltage:
            self._alpha_still_since = t
        if t - self._beta_still_since >= lim.frozen_time - 1e-9:
            return (f"frozen encoder: the pendulum count has not changed for {lim.frozen_time:g} s "
                    "while balancing (an upright pendulum is never that still)")
        if t - self._alpha_still_since >= lim.frozen_time - 1e-9:
            return (f"frozen encoder: the arm count has not changed for {lim.frozen_time:g} s "
                    f"while |u| >= {lim.frozen_voltage:g} V")
        return None

    def _change(self, new: str, why: str) -> None:
        old, self.state = self.state, new
        if self._on_change is not None and old != new:
            self._on_change(old, new, why)
