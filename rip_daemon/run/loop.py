"""The fixed-rate loop: read -> check -> step -> write -> record at absolute deadlines.

Deadlines are t0 + k T on the injected clock. A tick that starts one or more whole periods
late skips the periods it missed (no catch-up burst) and keeps the phase; every missed period
is counted in `overruns`. The loop decides nothing about safety: it reports every event (a
reading, a missed reading, a driver error, how late the tick was) to the supervisor and writes
what `supervisor.output()` allows. `simulate` (virtual clock) and `start` (wall clock) both run
exactly this code.
"""

from __future__ import annotations

import math
import time
from typing import Callable, Optional, Protocol, Sequence

from hal import Driver, HalError, ReadingMissed, TruthSource
from rip_daemon.control.interface import Controller
from rip_daemon.control.reference import Reference, StepSchedule
from rip_daemon.reports.summary import RunSummary
from rip_daemon.run.clock import Clock
from rip_daemon.run.move_request import MoveRequest
from rip_daemon.run.stats import Histogram
from rip_daemon.safety.faults import State
from rip_daemon.safety.supervisor import Supervisor
from rip_daemon.service.telemetry import TelemetryWriter


class Service(Protocol):
    """Bounded work done once per tick after the write (control socket, systemd notify)."""

    def poll(self, loop: "ControlLoop") -> None: ...


class ControlLoop:
    """Owns one run of the controller against one open driver."""

    def __init__(self, *, driver: Driver, controller: Controller, schedule: StepSchedule,
                 supervisor: Supervisor, clock: Clock, period_s: float,
                 telemetry: Optional[TelemetryWriter] = None,
                 summary: Optional[RunSummary] = None, services: Sequence[Service] = (),
                 on_overrun: Callable[[float, int], None] | None = None,
                 reference: Optional[Reference] = None) -> None:
        self.driver = driver
        self.controller = controller
        self.schedule = schedule
        self.reference = reference if reference is not None else Reference(schedule)
        self._was_balancing = False
        self._t_ref: Optional[float] = None
        self.last_latency_us = 0.0     # the last recorded tick's, for live viewers
        self.last_compute_us = 0.0
        self.last_truth: Optional[tuple[float, float, float, float]] = None  # the sim's true state then
        self.supervisor = supervisor
        self.clock = clock
        self.period_s = period_s
        self.telemetry = telemetry
        self.summary = summary
        self.services = list(services)
        self._on_overrun = on_overrun
        self.latency = Histogram()
        self.compute = Histogram()
        self.ticks = 0
        self.overruns = 0
        self.stop_reason: Optional[str] = None
        self.t = 0.0
        self.r = 0.0
        self.alpha = math.nan
        self.beta = math.nan
        self.u = 0.0                      # the voltage the driver confirmed last (NaN: unknown)
        self.final_u_confirmed: Optional[bool] = None   # set by the final tick
        self.close_error: Optional[str] = None           # what went wrong closing the driver (driver_closed)
        self.state_before_stop: Optional[State] = None  # what the run was doing when it was stopped
        self._truth = driver.ground_truth if isinstance(driver, TruthSource) else None
        self._observer_started = False
        self._held_excess = 0.0  # V of the last confirmed write that was a breakaway ramp's, not the law's

    @property
    def consecutive_late(self) -> int:
        """Late ticks in a row (what the systemd watchdog checks), as the supervisor counts them."""
        return self.supervisor.consecutive_late

    def request_move(self, angle: float) -> tuple[Optional[str], float, float]:
        """Move the arm to `angle` (rad, absolute), shaped as configured, planned in this call:
        (refusal or None, the seconds until the pendulum starts leaning into it, its duration).
        Asked between ticks; the supervisor says whether it may run. The daemon uses `ask_move`."""
        outcome = MoveRequest(self, angle, asynchronous=False).outcome
        assert outcome is not None
        return outcome

    def ask_move(self, angle: float) -> MoveRequest:
        """The same move, its plan made off the tick: poll the request on later ticks for its outcome."""
        return MoveRequest(self, angle)

    @property
    def reference_segment(self) -> Optional[tuple[int, float, int]]:
        """The reference change under way (number, level, engagement), while balancing."""
        return self.reference.segment_at(self._t_ref) if self._t_ref is not None else None

    @property
    def target(self) -> Optional[float]:
        """Where the arm ends once the planned moves have run (rad); None while not balancing."""
        return self.reference.target if self._was_balancing else None

    def request_stop(self, reason: str) -> None:
        """Ask the loop to end after the current tick (safe from signal handlers)."""
        if self.stop_reason is None:
            self.stop_reason = reason

    def run(self, duration: Optional[float] = None) -> str:
        """Tick until a stop is requested or `duration` seconds of loop time have passed.

        A latched fault does not end the run: the loop keeps ticking at 0 V, reporting the reason,
        until `stop`. Whatever ends the run (including an exception), the last tick writes 0 V
        and is recorded.
        """
        clock, period = self.clock, self.period_s
        t0 = clock.now()
        k = 0  # deadlines are t0 + k * period, never accumulated, so they do not drift
        deadline = t0
        try:
            while self.stop_reason is None:
                deadline = t0 + k * period
                if duration is not None and k * period >= duration - 1e-9:
                    self.request_stop("duration reached")
                    clock.sleep_until(deadline)  # the last tick of a timed run lands on its deadline
                    break
                clock.sleep_until(deadline)
                started = clock.now()
                wall_started = time.perf_counter()
                late = started - deadline
                self.latency.add(late * 1e6)
                missed = int(late // period) if late >= period else 0
                if missed:
                    k += missed
                    deadline = t0 + k * period
                    self._note_overrun(deadline - t0, missed, late)
                    self._propagate_stall(missed)
                else:
                    self.supervisor.on_timing(k * period, 0, self.overruns, late)
                self._tick(k * period, late, wall_started)
                k += 1
                for service in self.services:
                    service.poll(self)
        except BaseException as exc:
            self.request_stop(f"internal error: {type(exc).__name__}: {exc}")
            raise
        finally:
            self._final_tick(clock.now() - t0)
        return self.stop_reason or "stopped"

    # ----- one tick --------------------------------------------------------------------
    def _tick(self, t: float, late: float, wall_started: float) -> None:
        sup, ctrl = self.supervisor, self.controller
        try:
            alpha, beta = self.driver.read()
        except ReadingMissed as exc:
            alpha, beta = sup.on_missed_reading(t, exc.held, self.u)
        except HalError as exc:
            alpha = beta = math.nan
            sup.on_driver_error(t, exc)
        else:
            sup.observe(t, alpha, beta, self.u)
        balancing = sup.state is State.BALANCING
        swinging_up = sup.state is State.SWINGING_UP
        t_ref = t - sup.engaged_at if balancing and sup.engaged_at is not None else None
        reference = self.reference
        if balancing and not self._was_balancing:
            reference.engage(alpha)  # reference time restarts at 0, from where the arm is
        self._was_balancing = balancing
        setpoint = reference(t_ref) if t_ref is not None else None
        self._t_ref = t_ref
        r = setpoint.alpha if setpoint is not None else 0.0
        u = 0.0
        stepped = math.isfinite(alpha) and math.isfinite(beta)  # a NaN must not reach the observer's state
        if stepped:
            if not self._observer_started:  # zero velocity estimates at the first reading
                ctrl.reset(alpha, beta)
                self._observer_started = True
            if setpoint is not None and reference.shaped:
                u = ctrl.step(alpha, beta, r, enabled=balancing, swinging_up=swinging_up, nominal=setpoint)
            else:
                u = ctrl.step(alpha, beta, r, enabled=balancing, swinging_up=swinging_up)
        if sup.stalled:
            self._check_stall(t, alpha, beta)
        written = sup.output(t, u)
        u = self._write(t, written)  # what the motor really gets (NaN: unknown)
        # a breakaway ramp's excess is stiction's, not the linear model's (safety/breakaway_probe.py);
        # only what the device confirmed as written carries it
        self._held_excess = sup.probe_excess if u == written else 0.0
        if stepped:  # unknown (NaN): the last voltage the device confirmed is the best guess there is
            ctrl.applied((u if u == u else self.driver.last_written) - self._held_excess)
        saturated = ctrl.saturated and balancing
        self._record(t, r, alpha, beta, u, late, wall_started, t_ref, balancing, saturated)

    def _write(self, t: float, u: float) -> float:
        """Write `u`; returns the voltage the driver confirmed, 0 after a failed write that a
        safe-off could repair, NaN when the device confirmed nothing."""
        try:
            return self.driver.write(u)
        except HalError as exc:
            confirmed = self.driver.safe_off()  # 0 V before the report: its log line could block
            self.supervisor.on_driver_error(t, exc)
            return self._confirmed(t, confirmed)

    def _cut(self, t: float) -> float:
        """0 V by the driver's shortest path; NaN, and a latched fault, when it is not confirmed."""
        return self._confirmed(t, self.driver.safe_off())

    def _confirmed(self, t: float, confirmed: bool) -> float:
        """The voltage to report after a 0 V attempt: 0, or NaN and output_unconfirmed (with the
        driver's reason)."""
        if confirmed:
            return 0.0
        self.supervisor.on_output_unconfirmed(t, self.driver.safe_off_error)
        return math.nan

    def driver_closed(self, error: Optional[str]) -> None:
        """After the run, once the driver was closed: what went wrong there (None: nothing) is
        kept and reported to the supervisor (a driver fault unless one latched before)."""
        self.close_error = error
        if error is not None:
            self.supervisor.on_close_error(self.t, error)

    def _record(self, t: float, r: float, alpha: float, beta: float, u: float, late: float,
                wall_started: float, t_ref: Optional[float], balancing: bool, saturated: bool) -> None:
        compute_us = (time.perf_counter() - wall_started) * 1e6
        self.compute.add(compute_us)
        self.last_latency_us, self.last_compute_us = late * 1e6, compute_us
        self.ticks += 1
        self.t, self.r, self.alpha, self.beta, self.u = t, r, alpha, beta, u
        state = self.supervisor.state
        truth = self.last_truth = self._truth() if self._truth is not None else None  # read once a tick
        if self.telemetry is not None:
            fault = self.supervisor.fault_reason if state is State.FAULT else None
            self.telemetry.record(t, r, alpha, beta, self.controller.alpha_dot_hat,
                                  self.controller.beta_dot_hat, u, state, late * 1e6, compute_us, truth, fault)
        if self.summary is not None:
            self.summary.add(t_ref, r, alpha, beta, u, balancing, saturated, state is State.FAULT)

    def _note_overrun(self, t: float, missed: int, late: float) -> None:
        self.overruns += missed
        if self._on_overrun is not None:
            self._on_overrun(t, missed)
        self.supervisor.on_timing(t, missed, self.overruns, late)

    # ----- a host stall (docs/design.md "Host stalls") -----------------------------------
    def _propagate_stall(self, missed: int) -> None:
        """The device held the last voltage over `missed` periods: the observer predicts over
        them (a law without `propagate` steps once, as before)."""
        propagate = getattr(self.controller, "propagate", None)
        if propagate is not None and self._observer_started:
            if self._held_excess:  # the device held a breakaway ramp through the stall, excess and all
                propagate(missed, held_excess=self._held_excess)
            else:
                propagate(missed)

    def _check_stall(self, t: float, alpha: float, beta: float) -> None:
        """The first tick after a stall: the supervisor checks its reading and propagated estimate
        before the write (a fault makes it 0 V)."""
        ctrl = self.controller
        self.supervisor.on_stall_state(t, alpha, beta, ctrl.alpha_dot_hat, ctrl.beta_dot_hat)

    def _final_tick(self, t: float) -> None:
        """Stop: 0 V on the motor, then one last row, state `stopped`, with u = 0 when the device
        confirmed it (NaN and a latched output_unconfirmed fault when it did not)."""
        wall_started = time.perf_counter()
        self.state_before_stop = self.supervisor.state  # (an attribute read: nothing to wait for)
        u = self._cut(t)  # first: nothing below may stand between the stop and 0 V
        self.final_u_confirmed = u == 0.0
        self.supervisor.stop(self.stop_reason or "stopped")
        try:
            alpha, beta = self.driver.read()
        except ReadingMissed as exc:
            alpha, beta = exc.held
        except Exception:  # noqa: BLE001 - the last row is best effort; an earlier error is what matters
            alpha = beta = math.nan
        self._record(t, self.r, alpha, beta, u, 0.0, wall_started, None, False, False)
