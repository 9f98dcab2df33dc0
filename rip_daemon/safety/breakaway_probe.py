"""Make an arm that stiction holds move, so that a frozen pendulum encoder shows.

On a frictional arm the law can sit below the breakaway voltage while balancing: the arm count
stands still, and a pendulum balanced in its count reads exactly as one whose encoder froze
(docs/design.md, "On an arm that stiction may hold"). No rule that only watches can tell them
apart until the arm moves again, which can take a second. So once both counts have stood still
for `limits.stuck_arm_probe` while balancing, the supervisor raises the voltage in the direction
the law already pushes, RAMP_V_PER_S at a time, until the arm count changes (at most
PROBE_LONGEST_S, at most the ceiling): the arm's motion then drags a working pendulum out of its
count, and the model rule (pendulum_check.py) sees a frozen one within tens of milliseconds.
The voltage applied, probe included, is what the observer integrates (Controller.applied).
"""

from __future__ import annotations

import math

# V/s: the ramp's slope (0.25 V a tick at 200 Hz). Slower ramps disturb the hold less but find
# a freeze later (benchmarks/frozen_encoder_rigs.py, benchmarks/friction_compensation.py).
RAMP_V_PER_S = 50.0
PROBE_LONGEST_S = 0.05  # s: one probe's longest ramp; an arm that has not moved by then is left


class BreakawayProbe:
    """While balancing: after both counts stood still for `after_s`, the ramp that frees the arm."""

    def __init__(self, after_s: float, period_s: float, stuck_below_v: float, ceiling_v: float) -> None:
        """`stuck_below_v` (V): a ramp starts only from a law voltage under it (above it the arm
        should move by itself: the arm count rule's limits.frozen_voltage); `ceiling_v` (V): the
        ramp's highest voltage."""
        self.after_s = after_s
        self.period_s = period_s
        self.stuck_below_v = stuck_below_v
        self.ceiling_v = ceiling_v
        self.step_v = RAMP_V_PER_S * period_s
        self.probes = 0          # ramps started, for status and the summaries
        self._still_s = 0.0      # how long both counts have stood still
        self._level = 0.0        # the ramp's |voltage| now; 0: no ramp
        self._ramp_s = 0.0       # how long this hold's ramp has run

    def restart(self) -> None:
        """A new hold: a count changed, or balancing began."""
        self._still_s = self._ramp_s = self._level = 0.0

    def observe(self, da: float, db: float) -> None:
        """One balancing tick's count changes (rad since the last reading)."""
        if da != 0.0 or db != 0.0:
            self.restart()
        else:
            self._still_s += self.period_s

    def shape(self, u: float) -> float:
        """The voltage to write instead of the law's `u` this tick (u itself when no probe is due)."""
        if u == 0.0 or self._still_s < self.after_s - 1e-9 or self._ramp_s >= PROBE_LONGEST_S - 1e-9:
            return u
        if self._level == 0.0:
            if abs(u) >= self.stuck_below_v:
                return u
            self.probes += 1
            self._level = abs(u)
        self._level = min(self._level + self.step_v, self.ceiling_v)
        self._ramp_s += self.period_s
        return math.copysign(max(self._level, abs(u)), u)
