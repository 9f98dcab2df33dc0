"""Streaming run metrics: integrals, extremes and per-step tracking figures in O(steps) memory.

Integrals use the rectangle rule over the loop period (the voltage is held for a period, so
for u it is exact). Step figures follow docs/design.md: undershoot is the largest move against the
step direction from the previous setpoint, overshoot the largest move beyond the target, both
as fractions of |amplitude|; settling_s is when alpha enters and stays within `settle_band`
rad of the target before the next step (None when it never does).
"""

from __future__ import annotations

import math
from typing import Any, Optional

from rip_daemon.control.reference import StepSchedule

SETTLE_BAND_RAD = 0.02


class _StepWindow:
    def __init__(self, at: float, amplitude: float, before: float, after: float, end: float) -> None:
        self.at, self.amplitude, self.before, self.after, self.end = at, amplitude, before, after, end
        self.direction = 1.0 if amplitude >= 0 else -1.0
        self.min_progress = 0.0      # min of direction * (alpha - before)
        self.max_beyond = 0.0        # max of direction * (alpha - after)
        self.last_outside: Optional[float] = None
        self.last_t: Optional[float] = None
        self.last_error = math.nan
        self.max_abs_beta = 0.0

    def add(self, t: float, alpha: float, beta: float, band: float) -> None:
        s = self.direction
        self.min_progress = min(self.min_progress, s * (alpha - self.before))
        self.max_beyond = max(self.max_beyond, s * (alpha - self.after))
        err = abs(alpha - self.after)
        if err > band:
            self.last_outside = t
        self.last_t = t
        self.last_error = err
        self.max_abs_beta = max(self.max_abs_beta, abs(beta))

    def result(self, period: float, band: float) -> dict[str, Any]:
        amp = abs(self.amplitude)
        reached = self.last_t is not None
        settled = reached and self.last_error <= band
        settling = None
        if settled:
            settling = 0.0 if self.last_outside is None else self.last_outside + period - self.at
        return {
            "at": self.at, "amplitude": self.amplitude, "reached": reached,
            "undershoot": (max(0.0, -self.min_progress) / amp) if reached and amp else None,
            "overshoot": (self.max_beyond / amp) if reached and amp else None,
            "settling_s": settling,
            "final_abs_error": self.last_error if reached else None,
            "max_abs_beta": self.max_abs_beta if reached else None,
        }


class RunSummary:
    """Accumulates what `simulate --json` and the daemon's end-of-run summary report."""

    def __init__(self, schedule: StepSchedule, period_s: float, settle_band: float = SETTLE_BAND_RAD,
                 window_end: float = math.inf, fall_angle: float = math.inf) -> None:
        self.period = period_s
        self.band = settle_band
        self.ticks = 0
        self.balancing_ticks = 0
        self.saturated_ticks = 0
        self.max_abs_beta = 0.0
        self.max_abs_u = 0.0
        self._after_fault = False
        self._balanced = False
        self._first_engagement_over = False
        self._fall_angle = fall_angle
        self.passed_fall_angle = False   # |beta| ever beyond limits.pendulum_angle once balancing began
        self.x1_sq = self.x2_sq = self.u_abs = self.u_sq = 0.0
        steps = schedule.steps
        self._windows = [
            _StepWindow(s.at, s.amplitude, schedule.level_before(i), schedule.level_after(i),
                        steps[i + 1].at if i + 1 < len(steps) else window_end)
            for i, s in enumerate(steps)
        ]

    def add(self, t_ref: Optional[float], r: float, alpha: float, beta: float, u: float,
            balancing: bool, saturated: bool, fault: bool = False) -> None:
        """One tick; t_ref is the reference time (None while not balancing), fault: state is `fault`.

        max_abs_beta and passed_fall_angle count from the first balancing tick (a pendulum that
        hangs or is being swung up has not fallen); max_abs_beta and the step figures end with
        the first engagement (the first tick that is no longer balancing, a fall's included).
        """
        self.ticks += 1
        if self._balanced and not balancing:
            self._first_engagement_over = True  # the step figures are those of the first engagement
        self._balanced = self._balanced or balancing
        if self._balanced and abs(beta) > self._fall_angle:
            self.passed_fall_angle = True
        if self._balanced and not self._after_fault:  # what a fallen pendulum does once the motor is off is not the controller's
            if abs(beta) > self.max_abs_beta and math.isfinite(beta):
                self.max_abs_beta = abs(beta)
            self._after_fault = fault or self._first_engagement_over
        if not math.isfinite(u):  # the device did not confirm a voltage: nothing to add up
            return
        if abs(u) > self.max_abs_u:
            self.max_abs_u = abs(u)
        if saturated:
            self.saturated_ticks += 1
        if not balancing or t_ref is None or not (math.isfinite(alpha) and math.isfinite(beta)):
            return
        self.balancing_ticks += 1
        T = self.period
        e = alpha - r
        self.x1_sq += e * e * T
        self.x2_sq += beta * beta * T
        self.u_abs += abs(u) * T
        self.u_sq += u * u * T
        if self._first_engagement_over:
            return
        for w in self._windows:  # a handful of steps: a scan is cheaper than bookkeeping
            if w.at <= t_ref + 1e-9 < w.end:
                w.add(t_ref, alpha, beta, self.band)

    def as_dict(self) -> dict[str, Any]:
        return {
            "max_abs_beta": self.max_abs_beta,
            "max_abs_u": self.max_abs_u,
            "saturated_fraction": self.saturated_ticks / self.balancing_ticks if self.balancing_ticks else 0.0,
            "integrals": {"x1_sq": self.x1_sq, "x2_sq": self.x2_sq, "u_abs": self.u_abs, "u_sq": self.u_sq},
            "settle_band_rad": self.band,
            "steps": [w.result(self.period, self.band) for w in self._windows],
        }
