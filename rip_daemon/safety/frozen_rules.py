"""The frozen-encoder rules the supervisor applies while it drives the motor, in one place.

An upright pendulum is unstable, so its count cannot stay the same for long while it is balanced,
nor while the arm's motion drags it away (pendulum_check.py); the arm count cannot stay the same
while a large voltage drives the motor; an arm that stiction may hold is allowed for
(still_count.py) and made to move when both counts stand still (breakaway_probe.py).
docs/design.md says what each rule assumes and gives the figures.
"""

from __future__ import annotations

from typing import Optional

from rip_daemon.config import LimitsConfig
from rip_daemon.safety.breakaway_probe import BreakawayProbe
from rip_daemon.safety.pendulum_check import FrozenPendulumCheck
from rip_daemon.safety.still_count import StillCountClock


class FrozenEncoderRules:
    """Whether an encoder has stopped counting, judged one tick at a time."""

    def __init__(self, limits: LimitsConfig, period_s: float, pendulum_check: Optional[FrozenPendulumCheck],
                 arm_may_stick: bool, arm_deadband: float = 0.0) -> None:
        """`pendulum_check`: the model-based check, if the design gives one; `arm_may_stick`: the
        config's compensation declares a deadband or friction that can hold the arm still;
        `arm_deadband` (V): the deadband it declares, where a breakaway ramp starts."""
        self.limits = limits
        self._check = pendulum_check
        # the pendulum count's hold, not counting what an arm stiction holds explains
        self._beta_still = StillCountClock(limits.frozen_time, period_s, limits.frozen_voltage if arm_may_stick else 0.0,
                                           pendulum_check.eq.growth_rate if pendulum_check is not None else None)
        self.probe = (BreakawayProbe(limits.stuck_arm_probe, period_s, limits.frozen_voltage,
                                     min(2.0 * limits.frozen_voltage, limits.voltage), start_v=arm_deadband)
                      if arm_may_stick and limits.stuck_arm_probe > 0.0 else None)
        self._alpha_still_since = 0.0
        self._check_restart = True  # the model check starts its fit afresh at the next regular sample

    def restart(self, t: float) -> None:
        """The motor is driven from now on (balancing or a swing-up began): every hold starts here."""
        self._alpha_still_since = t
        self._beta_still.restart(t)
        self._check_restart = True
        if self.probe is not None:
            self.probe.restart()

    def balancing(self, t: float, alpha: float, beta: float, da: float, db: float, u_applied: float,
                  irregular: bool, state: str) -> Optional[str]:
        """One balancing tick (`irregular`: the reading is held or late, so the model check skips
        it and restarts after it): what is frozen, else None."""
        if self.probe is not None:
            self.probe.observe(da, db, irregular)
        lim, check = self.limits, self._check
        if check is not None:
            if irregular:
                self._check_restart = True
            elif db != 0.0 or self._check_restart:
                check.restart(alpha, beta)
                self._check_restart = False
            else:
                moved = check.add(alpha)
                if moved > lim.frozen_residual:
                    return (f"the pendulum count has not changed for {check.held_for:.3f} s while the "
                            f"arm's motion says the pendulum moved {moved:.4f} rad "
                            f"(limits.frozen_residual {lim.frozen_residual:g})")
        return self.counts(t, da, db, u_applied, state)

    def counts(self, t: float, da: float, db: float, u_applied: float, state: str) -> Optional[str]:
        """The count rules alone (also while swinging up): a count that stands still for
        frozen_time while the motor is driven."""
        lim = self.limits
        pendulum = self._beta_still.tick(t, da, db, u_applied, state)
        if da != 0.0 or abs(u_applied) < lim.frozen_voltage:
            self._alpha_still_since = t
        if pendulum is not None:
            return pendulum
        if t - self._alpha_still_since >= lim.frozen_time - 1e-9:
            return (f"the arm count has not changed for {lim.frozen_time:g} s "
                    f"while |u| >= {lim.frozen_voltage:g} V")
        return None

    def shape(self, u: float) -> float:
        """The voltage to write while balancing: the law's `u`, or the breakaway probe's ramp."""
        return self.probe.shape(u) if self.probe is not None else u

    @property
    def probes(self) -> int:
        """Breakaway ramps started so far (0 when the arm cannot stick)."""
        return self.probe.probes if self.probe is not None else 0
