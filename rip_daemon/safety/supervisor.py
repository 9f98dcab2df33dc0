"""The safety state machine: the one place that decides when the motor may be driven, and why not.

waiting_upright --(|beta| < engage_angle, held nearly still for engage_hold)--> balancing
waiting_upright --(swing-up configured; hanging within start_angle, nearly still for engage_hold)--> swinging_up
swinging_up --(|beta| < catch_angle)--> balancing
balancing --(fall, on_fall: swing_up)--> swinging_up
balancing --(fall, otherwise)--> fault --(fall_holdoff)--> waiting_upright
balancing, swinging_up --(arm limit, frozen encoder, too many swing-ups a minute)--> fault (latched)
any --(bad reading, driver error, non-finite output)--> fault (latched)
balancing, swinging_up --(a host stall longer than loop.max_stall_s, or after which the pendulum
                          is past recovering: safety/stall.py)--> fault (latched overrun)
any --(stop)--> stopped

The loop only reports what happened (a reading, a missed reading, a driver error, how late a tick
was) and asks `output()` what to write: the controller's voltage in `balancing` and `swinging_up`
(while balancing on an arm that may stick, a breakaway ramp when both counts stood still:
breakaway_probe.py), else 0 V, in the very tick the state changes. Each fault is a `FaultKind`: whether it latches, its exit code.
"""

from __future__ import annotations

import math
from collections import deque
from typing import Callable, Optional

from hal.errors import HalError
from rip_daemon.config import LimitsConfig, SwingUpConfig
from rip_daemon.control.swing_energy import CATCH_ENERGY_MAX  # the catch gate shares it with the pump
from rip_daemon.errors import EXIT_OK
from rip_daemon.safety import moves
from rip_daemon.safety.faults import Fault, FaultKind, State
from rip_daemon.safety.hold import HoldTimer
from rip_daemon.safety.readings import implausible_reading
from rip_daemon.safety.stall import StallRule, StallWatch
from rip_daemon.safety.timing import TimingChecks
from rip_daemon.safety.frozen_rules import FrozenEncoderRules
from rip_daemon.safety.pendulum_check import FrozenPendulumCheck

_RATE_FILTER_S = 0.05  # time constant of the "held still" rate estimate
_ATTEMPT_WINDOW_S = 60.0  # swing_up.max_attempts_per_minute counts the starts in this window
# A swing-up starts only with the arm within this fraction of limits.arm_angle: pumping swings it
# about 1-2 rad either way, and the pump brakes from 0.85 of the limit.
SWING_START_ARM_FRACTION = 0.5
# After a fall the swing-up resumes at once only with the arm inside the zone the pump brakes
# from (0.85 of the limit, control/swing_up.py BRAKE_FRACTION); further out, the hold-off.
FALL_SWING_ARM_FRACTION = 0.85

StateChange = Callable[[State, State, str], None]
FaultSeen = Callable[[Fault], None]


class Supervisor(TimingChecks):
    """Checks every reading and event, decides the state and the voltage that may be written."""

    def __init__(self, limits: LimitsConfig, period_s: float, *, engage_at_once: bool = False,
                 max_consecutive_overruns: Optional[int] = None, on_change: StateChange | None = None,
                 on_fault: FaultSeen | None = None,
                 pendulum_check: FrozenPendulumCheck | None = None,
                 swing_up: SwingUpConfig | None = None,
                 pendulum_energy: Callable[[float, float], float] | None = None,
                 arm_may_stick: bool = False, arm_deadband: float = 0.0,
                 catch_region: Callable[[float, float], bool] | None = None,
                 stall_rule: StallRule | None = None) -> None:
        self.limits = limits
        self.period_s = period_s
        self.engage_hold = limits.engage_hold
        # `simulate`: the paper's simulations start balancing at t = 0 from any state inside the
        # fall limit; only that first engagement skips the hold (after a fall it applies as usual)
        self._engage_at_once = engage_at_once
        self.max_consecutive_overruns = max_consecutive_overruns  # deprecated rule; None: off
        self.stall_rule = stall_rule
        self._stall = StallWatch(stall_rule)  # the stall this tick follows, if any
        self.state = State.WAITING
        self.latest: Optional[Fault] = None      # the latest fault, kept for `status`
        self.first: Optional[Fault] = None       # the first fault of the run
        self.latched = False
        self.falls = 0
        self.missed_readings = 0                 # ticks whose reading the driver could not refresh
        self.consecutive_late = 0                # late ticks in a row, as the loop reported them
        self.engaged_at: Optional[float] = None  # reference time origin
        self._on_change = on_change
        self._on_fault = on_fault
        self._prev: tuple[float, float] | None = None
        self._rate_a = 0.0
        self._rate_b = 0.0
        self._upright = HoldTimer()   # upright and still, for engaging by hand
        self._hanging = HoldTimer()   # hanging and still, for starting a swing-up
        self._fault_until = 0.0
        # the frozen-encoder rules; arm_may_stick: the config's friction may hold the arm
        self._frozen_rules = FrozenEncoderRules(limits, period_s, pendulum_check, arm_may_stick, arm_deadband)
        self.probe_excess = 0.0  # V the last output() added to the law's voltage (a breakaway ramp)
        self._irregular_sample = False  # this tick's reading is held or late: the check skips it
        self._swing = swing_up
        self._swing_allowed = swing_up is not None  # on_fall: wait ends it at the first fall
        self._swing_starts: deque[float] = deque()
        self._energy = pendulum_energy           # (beta, beta') -> normalised energy, for the catch
        self._catch_region = catch_region        # (alpha, beta) -> can the balancing law take it from here
        self._swing_started = 0.0
        self.catches = 0                         # swinging_up -> balancing hand-overs
        self.first_catch_t: Optional[float] = None

    # ----- what status and the exit code read ------------------------------------------
    @property
    def swing_up(self) -> Optional[SwingUpConfig]:
        """The swing-up settings, None when it is not configured."""
        return self._swing

    @property
    def swing_allowed(self) -> bool:
        """Whether a hanging pendulum would be swung up now (on_fall: wait ends it at a fall)."""
        return self._swing_allowed

    @property
    def fault_reason(self) -> Optional[str]:
        """The latest fault's sentence (a latched fault keeps its first reason)."""
        return self.latest.reason if self.latest is not None else None

    @property
    def first_fault(self) -> Optional[str]:
        """The first fault's sentence of the run, if any."""
        return self.first.reason if self.first is not None else None

    @property
    def exit_code(self) -> int:
        """0 unless a fault latched; then the exit code of that fault's kind (3 driver, 4 safety)."""
        if not self.latched or self.latest is None:
            return EXIT_OK
        return self.latest.kind.exit_code

    # ----- events the loop reports, once per tick ----------------------------------------
    def observe(self, t: float, alpha: float, beta: float, u_applied: float) -> State:
        """Check this tick's reading (u_applied: the voltage on the motor until now)."""
        try:
            return self._observe(t, alpha, beta, u_applied)
        finally:
            self._irregular_sample = False

    def _observe(self, t: float, alpha: float, beta: float, u_applied: float) -> State:
        if self.state is State.STOPPED:
            return self.state
        prev = self._prev
        # after a stall the reading is that many periods after the last one
        problem = implausible_reading(alpha, beta, prev, self.limits.max_jump, 1 + self._stall.missed_before)
        if problem is not None:
            if math.isfinite(alpha) and math.isfinite(beta):
                self._prev = (alpha, beta)
            return self.fault(t, FaultKind.IMPLAUSIBLE_READING, problem)
        self._prev = (alpha, beta)
        db_rate = math.nan
        if prev is not None:
            da = alpha - prev[0]
            db = math.remainder(beta - prev[1], 2.0 * math.pi)  # beta wraps at +/-pi when hanging
            self._update_still(da, db)
            db_rate = db / self.period_s
            frozen = None
            if self.state is State.BALANCING:
                frozen = self._frozen_rules.balancing(t, alpha, beta, da, db, u_applied,
                                                      self._irregular_sample, str(self.state))
            elif self.state is State.SWINGING_UP:
                frozen = self._frozen_rules.counts(t, da, db, u_applied, str(self.state))
            if frozen is not None:
                return self.fault(t, FaultKind.FROZEN_ENCODER, frozen)
        if self.state is State.FAULT:
            if not self.latched and t >= self._fault_until:
                self._change(State.WAITING, "fall hold-off over")
                self._upright.since = self._hanging.since = None
            return self.state
        if self.state is State.WAITING:
            if self._swing_allowed and self._may_start_swing(t, alpha, beta):
                return self._start_swing(t, f"pendulum hanging still (beta={beta:.3f} rad)")
            if self._may_engage(t, alpha, beta):
                self._engage(t, f"pendulum upright (beta={beta:.3f} rad)")
            return self.state
        if self.state is State.SWINGING_UP:
            swing = self._swing
            if abs(alpha) > self.limits.arm_angle:
                return self._arm_limit(t, alpha)
            if t - self._swing_started >= swing.max_swing_time - 1e-9:  # type: ignore[union-attr]
                return self.fault(t, FaultKind.SWING_UP_ATTEMPTS,
                                  f"pumping for {swing.max_swing_time:g} s without a catch "  # type: ignore[union-attr]
                                  "(controller.swing_up.max_swing_time)")
            # a held or late reading says nothing about the rate: no catch on it
            if (abs(beta) < swing.catch_angle and not self._irregular_sample  # type: ignore[union-attr]
                    and self._catchable(alpha, beta, db_rate)):
                self.catches += 1
                if self.first_catch_t is None:
                    self.first_catch_t = t
                self._engage(t, f"caught (beta={beta:.3f} rad)")
            return self.state
        if abs(alpha) > self.limits.arm_angle:  # first: a fall past the arm limit must not start a swing-up
            return self._arm_limit(t, alpha)
        if abs(beta) > self.limits.pendulum_angle:
            stalled = self._stall.fall(f"|beta| = {abs(beta):.3f} rad > limits.pendulum_angle {self.limits.pendulum_angle:g}")
            if stalled is not None:  # the host let it fall: that is the reason, and it latches
                return self.fault(t, FaultKind.OVERRUN, stalled)
            self.falls += 1
            return self.fault(t, FaultKind.FALL, f"|beta| = {abs(beta):.3f} rad > limits.pendulum_angle "
                                                 f"{self.limits.pendulum_angle:g}")
        return self.state

    def on_missed_reading(self, t: float, held: tuple[float, float], u_applied: float) -> tuple[float, float]:
        """The driver could not refresh this tick's reading: count it, check and use the held one.

        The link gives itself up (a driver error) after its own limit of missed ticks in a row;
        until then one stale sample is what the observer gets, as a real sampler would hold it.
        """
        self.missed_readings += 1
        self._irregular_sample = True
        self.observe(t, held[0], held[1], u_applied)
        return held

    def on_driver_error(self, t: float, error: HalError) -> State:
        """A read or write failed: a latched driver fault (exit 3)."""
        return self.fault(t, FaultKind.DRIVER_ERROR, str(error))

    def on_output_unconfirmed(self, t: float, why: Optional[str] = None) -> State:
        """The device did not confirm 0 V (`why`: the driver's reason): a latched fault (exit 3)
        that supersedes any other."""
        if self.latest is not None and self.latest.kind is FaultKind.OUTPUT_UNCONFIRMED:
            return self.state
        return self.fault(t, FaultKind.OUTPUT_UNCONFIRMED,
                          "the device did not confirm 0 V: the motor may still be energised" + (f" ({why})" if why else ""))

    def on_close_error(self, t: float, detail: str) -> None:
        """Closing the driver went wrong (after stop: the state stays): a latched driver fault
        (exit 3), unless a fault latched before, whose first reason and exit code stand."""
        if not self.latched:
            self._record(Fault(FaultKind.DRIVER_ERROR, t, detail))

    def output(self, t: float, u: float) -> float:
        """The voltage that may be written now: the controller's `u` while balancing or swinging
        up (while balancing with a breakaway probe due, the probe's ramp), else 0 V."""
        self.probe_excess = 0.0
        if self.state is not State.BALANCING and self.state is not State.SWINGING_UP:
            return 0.0
        if not math.isfinite(u):
            self.fault(t, FaultKind.NON_FINITE_OUTPUT, f"the controller asked for {u!r} V")
            return 0.0
        if self.state is State.BALANCING:
            written = self._frozen_rules.shape(u)
            self.probe_excess = written - u
            return written
        return u

    @property
    def stuck_arm_probes(self) -> int:
        """Breakaway ramps started so far (0 when the config's arm cannot stick)."""
        return self._frozen_rules.probes

    def move_refusal(self, angle: float, start: float, shaped: bool, alpha: float = math.nan,
                     r: float = math.nan) -> Optional[str]:
        """Why a run-time move from `start` to `angle` may not be planned now, or None (the
        rules: safety/moves.py)."""
        if self.state is not State.BALANCING:
            why = f" ({self.fault_reason})" if self.state is State.FAULT and self.fault_reason else ""
            return f"moves are taken only while balancing; the daemon is {self.state}{why}"
        return moves.move_refusal(self.limits, angle, start, shaped, alpha, r, swing_up=self._swing is not None)

    def plan_refusal(self, max_abs_beta: float, max_abs_u: float) -> Optional[str]:
        """Why a planned move may not run (safety/moves.py)."""
        return moves.plan_refusal(self.limits, max_abs_beta, max_abs_u)

    def fault(self, t: float, kind: FaultKind, detail: str) -> State:
        """Enter `fault` (0 V from this tick on; `swinging_up` after a fall with on_fall: swing_up);
        a latched fault lasts until stop and keeps its reason, unless the output itself is
        unconfirmed: that one supersedes it."""
        if self.state is State.STOPPED or (self.latched and kind is not FaultKind.OUTPUT_UNCONFIRMED):
            return self.state
        fault = Fault(kind, t, detail)
        self._fault_until = t + self.limits.fall_holdoff
        self.engaged_at = None
        self._record(fault)
        arm_room = self._prev is not None and abs(self._prev[0]) < FALL_SWING_ARM_FRACTION * self.limits.arm_angle
        if kind is FaultKind.FALL and self._swing is not None:
            # no hold-off, no stillness: catch it on its way; but only with the arm's room to pump
            # (otherwise the hold-off and a still hanging pendulum, as after any fall)
            if self._swing.on_fall == "swing_up" and arm_room:
                return self._start_swing(t, f"{fault.reason}; swinging up again")
            if self._swing.on_fall == "wait":
                self._swing_allowed = False  # a hand raises it from now on
        self._change(State.FAULT, fault.reason)
        return self.state

    def _record(self, fault: Fault) -> None:
        """Keep `fault` as the latest (and the first, if it is), latch it if its kind does, say it."""
        self.latest = fault
        if self.first is None:
            self.first = fault
        self.latched = self.latched or fault.kind.latches
        if self._on_fault is not None:
            self._on_fault(fault)

    def stop(self, reason: str = "stopped") -> None:
        """Enter `stopped` (0 V); nothing leaves it."""
        if self.state is not State.STOPPED:
            self._change(State.STOPPED, reason)

    # ----- helpers ---------------------------------------------------------------------
    def _engage(self, t: float, why: str) -> None:
        self.engaged_at = t
        self._frozen_rules.restart(t)
        self._change(State.BALANCING, why)

    def _start_swing(self, t: float, why: str) -> State:
        """Enter `swinging_up`, unless it has started too often this last minute (a latched fault)."""
        starts = self._swing_starts
        while starts and starts[0] <= t - _ATTEMPT_WINDOW_S:
            starts.popleft()
        allowed = self._swing.max_attempts_per_minute  # type: ignore[union-attr]
        if len(starts) >= allowed:
            return self.fault(t, FaultKind.SWING_UP_ATTEMPTS,
                              f"{len(starts)} swing-ups in the last {_ATTEMPT_WINDOW_S:g} s "
                              f"(controller.swing_up.max_attempts_per_minute {allowed})")
        starts.append(t)
        self._swing_started = t
        self._frozen_rules.restart(t)
        self._upright.since = None
        self._change(State.SWINGING_UP, why)
        return self.state

    def _arm_limit(self, t: float, alpha: float) -> State:
        return self.fault(t, FaultKind.ARM_LIMIT, f"|alpha| = {abs(alpha):.3f} rad > limits.arm_angle "
                                                  f"{self.limits.arm_angle:g}")

    def _catchable(self, alpha: float, beta: float, beta_rate: float) -> bool:
        """Slow enough to catch: the pendulum's energy (from the last two readings) at most
        CATCH_ENERGY_MAX above the upright's (one flying through the top is left to the pump,
        which takes energy out); and, when the session gave one, inside the catch region
        (control/swing_catch.py: the balancing law, saturated, holds it from this state on the
        design's model with margins). A pass outside it is left to the pump: the pendulum
        swings on and is caught on a later pass, instead of falling a few ticks after a catch."""
        if self._energy is not None and not (math.isfinite(beta_rate)
                                             and self._energy(beta, beta_rate) <= CATCH_ENERGY_MAX):
            return False
        return self._catch_region is None or self._catch_region(alpha, beta)

    def _may_start_swing(self, t: float, alpha: float, beta: float) -> bool:
        """Hanging within swing_up.start_angle and held nearly still for engage_hold: a service
        that restarts while the pendulum still swings must not lunge at it."""
        lim = self.limits
        hanging = (abs(math.remainder(beta - math.pi, 2.0 * math.pi)) < self._swing.start_angle  # type: ignore[union-attr]
                   and abs(alpha) < SWING_START_ARM_FRACTION * lim.arm_angle)
        if self._engage_at_once:
            self._engage_at_once = not hanging
            return hanging
        return self._hanging.held(t, hanging and self._still(), self.engage_hold)

    def _may_engage(self, t: float, alpha: float, beta: float) -> bool:
        lim = self.limits
        if self._engage_at_once:
            self._engage_at_once = False
            return abs(beta) <= lim.pendulum_angle and abs(alpha) < lim.arm_angle
        upright = abs(beta) < lim.engage_angle and abs(alpha) < lim.arm_angle
        if self.engage_hold == 0.0:
            return upright
        return self._upright.held(t, upright and self._still(), self.engage_hold)

    def _still(self) -> bool:
        """Both rates under limits.engage_still_rate: the pendulum is "held nearly still"."""
        return max(abs(self._rate_a), abs(self._rate_b)) < self.limits.engage_still_rate

    def _update_still(self, da: float, db: float) -> None:
        w = self.period_s / (_RATE_FILTER_S + self.period_s)
        self._rate_a += w * (da / self.period_s - self._rate_a)
        self._rate_b += w * (db / self.period_s - self._rate_b)

    def _change(self, new: State, why: str) -> None:
        old, self.state = self.state, new
        if self._on_change is not None and old is not new:
            self._on_change(old, new, why)
