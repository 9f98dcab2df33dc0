"""Make an arm that stiction holds move, so that a frozen pendulum encoder shows.

On a frictional arm the law can sit below the breakaway voltage while balancing: the arm count
stands still, and a pendulum balanced in its count reads exactly as one whose encoder froze
(docs/design.md, "On an arm that stiction may hold"). No rule that only watches can tell them
apart until the arm moves again, which can take a second. So once both counts have stood still
for `limits.stuck_arm_probe` while balancing, the supervisor ramps the voltage in the direction
the law pushes as the ramp starts: from the compensation's deadband (below it the motor gets
nothing), RAMP_V_PER_S at a time, until the arm count changes, at most PROBE_LONGEST_S and at most
the ceiling. The arm's motion then drags a working pendulum out of its count, and the model rule
(pendulum_check.py) sees a frozen one. A law that turns round or asks for 0 V, a held or late
reading, or the end of balancing ends the ramp and starts the wait anew; a ramp that ran its
whole time without the arm moving is not repeated until a count changes (the arm's encoder may
be the frozen one, or stiction holds at the ceiling). What the ramp adds beyond the law is not a
voltage the linear model knows (stiction takes it while the arm is stuck), so the loop keeps it
out of the observer (Supervisor.probe_excess) as the controller keeps its friction feedforward out:
exact while the arm is stuck, not in the tick or two it slides before its count changes (the
readings after correct that); a host stall after a ramp tick is predicted under the whole ramp.
"""

from __future__ import annotations

import math

# V/s: the ramp's slope (0.25 V a tick at 200 Hz). Slower ramps disturb the hold less but find
# a freeze later (benchmarks/frozen_encoder_rigs.py, benchmarks/friction_compensation.py).
RAMP_V_PER_S = 50.0
# s: one ramp's longest (16 ticks at 200 Hz: from a 0.65 V deadband to the 4 V ceiling, the
# family's 2.2 V breakaway reached by the 8th); an arm that has not moved by then is left
PROBE_LONGEST_S = 0.08


class BreakawayProbe:
    """While balancing: after both counts stood still for `after_s`, the ramp that frees the arm."""

    def __init__(self, after_s: float, period_s: float, stuck_below_v: float, ceiling_v: float,
                 start_v: float = 0.0) -> None:
        """`stuck_below_v` (V): a ramp starts only from a law voltage under it (above it the arm
        should move by itself: the arm count rule's limits.frozen_voltage); `ceiling_v` (V): the
        ramp's highest voltage; `start_v` (V): the lowest it starts from (the deadband the
        compensation declares: less moves nothing)."""
        self.after_s = after_s
        self.period_s = period_s
        self.stuck_below_v = stuck_below_v
        self.ceiling_v = ceiling_v
        self.start_v = min(start_v, ceiling_v)
        self.step_v = RAMP_V_PER_S * period_s
        self.probes = 0          # ramps started, for status and the summaries
        self._still_s = 0.0      # how long both counts have stood still
        self._level = 0.0        # the ramp's |voltage| now; 0: no ramp
        self._sign = 0.0         # the ramp's direction, the law's as it started
        self._ramp_s = 0.0       # how long this hold's ramp has run

    def restart(self) -> None:
        """A new hold: a count changed, balancing began, or the reading was held or late."""
        self._still_s = self._ramp_s = self._level = 0.0

    def observe(self, da: float, db: float, irregular: bool = False) -> None:
        """One balancing tick's count changes (rad since the last reading); `irregular`: the
        reading is held or late, so its stillness says nothing."""
        if da != 0.0 or db != 0.0 or irregular:
            self.restart()
        else:
            self._still_s += self.period_s

    def shape(self, u: float) -> float:
        """The voltage to write instead of the law's `u` this tick (u itself when no ramp is due)."""
        if self._level == 0.0:
            if (u == 0.0 or abs(u) >= self.stuck_below_v or self._still_s < self.after_s - 1e-9
                    or self._ramp_s > 0.0):
                return u
            self.probes += 1
            self._sign = math.copysign(1.0, u)
            self._level = max(abs(u), self.start_v)
        elif u * self._sign <= 0.0:  # the law turned round or asks for 0 V: its voltage, and the wait anew
            self._level = self._ramp_s = self._still_s = 0.0
            return u
        elif self._ramp_s >= PROBE_LONGEST_S - 1e-9:  # run its time: not again until a count changes
            self._level = 0.0
            return u
        else:
            self._level = min(self._level + self.step_v, self.ceiling_v)
        self._ramp_s += self.period_s
        return self._sign * max(self._level, abs(u))
