"""The fixed-rate loop: read -> check -> step -> write -> record at absolute deadlines.

Deadlines are t0 + k T on the injected clock. A tick that starts one or more whole periods
late skips the periods it missed (no catch-up burst) and keeps the phase; every missed period
is counted in `overruns`, and `max_consecutive_overruns` late ticks in a row is a fault.
`simulate` (virtual clock) and `start` (wall clock) both run exactly this code.
"""

from __future__ import annotations

import math
import time
from typing import Callable, Optional, Protocol, Sequence

from hal import Driver, HalError
from rip_daemon.run.clock import Clock
from rip_daemon.control.observer_lqr import ObserverLqrController
from rip_daemon.control.reference import StepSchedule
from rip_daemon.run.stats import Histogram
from rip_daemon.reports.summary import RunSummary
from rip_daemon.safety.supervisor import BALANCING, FAULT, Supervisor
from rip_daemon.service.telemetry import TelemetryWriter


DRIVER_FAULT_PREFIX = "driver error: "  # a latched fault with this reason is the driver failing (exit 3)


class Service(Protocol):
    """Bounded work done once per tick after the write (control socket, systemd notify)."""

    def poll(self, loop: "ControlLoop") -> None: ...


class ControlLoop:
    """Owns one run of the controller against one open driver."""

    def __init__(self, *, driver: Driver, controller: ObserverLqrController, schedule: StepSchedule,
                 supervisor: Supervisor, clock: Clock, period_s: float,
                 max_consecutive_overruns: int = 3, telemetry: Optional[TelemetryWriter] = None,
                 summary: Optional[RunSummary] = None, services: Sequence[Service] = (),
                 on_overrun: Callable[[float, int], None] | None = None) -> None:
        self.driver = driver
        self.controller = controller
        self.schedule = schedule
        self.supervisor = supervisor
        self.clock = clock
        self.period_s = period_s
        self.max_consecutive_overruns = max_consecutive_overruns
        self.telemetry = telemetry
        self.summary = summary
        self.services = list(services)
        self._on_overrun = on_overrun
        self.latency = Histogram()
        self.compute = Histogram()
        self.ticks = 0
        self.overruns = 0
        self.consecutive_late = 0
        self.stop_reason: Optional[str] = None
        self.t = 0.0
        self.r = 0.0
        self.alpha = math.nan
        self.beta = math.nan
        self.u = 0.0
        self._record_truth = driver.ground_truth() is not None
        self._observer_started = False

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
                if late >= period:
                    missed = int(late // period)
                    k += missed
                    deadline = t0 + k * period
                    self._note_overrun(deadline - t0, missed)
                else:
                    self.consecutive_late = 0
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
        except HalError as exc:
            alpha = beta = math.nan
            sup.fault(t, f"{DRIVER_FAULT_PREFIX}{exc}")
        else:
            sup.observe(t, alpha, beta, self.u)
        balancing = sup.state == BALANCING
        t_ref = t - sup.engaged_at if balancing and sup.engaged_at is not None else None
        r = self.schedule(t_ref) if t_ref is not None else 0.0
        if math.isfinite(alpha) and math.isfinite(beta):
            if not self._observer_started:  # zero velocity estimates at the first reading
                ctrl.reset(alpha, beta)
                self._observer_started = True
            u = ctrl.step(alpha, beta, r, enabled=balancing)
        else:
            u = 0.0
        u = self._write(t, u)
        saturated = ctrl.saturated and balancing
        self._record(t, r, alpha, beta, u, late, wall_started, t_ref, balancing, saturated)

    def _write(self, t: float, u: float) -> float:
        try:
            return self.driver.write(u)
        except HalError as exc:
            self.supervisor.fault(t, f"{DRIVER_FAULT_PREFIX}{exc}")
            self.driver.safe_off()
            return 0.0

    def _record(self, t: float, r: float, alpha: float, beta: float, u: float, late: float,
                wall_started: float, t_ref: Optional[float], balancing: bool, saturated: bool) -> None:
        compute_us = (time.perf_counter() - wall_started) * 1e6
        self.compute.add(compute_us)
        self.ticks += 1
        self.t, self.r, self.alpha, self.beta, self.u = t, r, alpha, beta, u
        state = self.supervisor.state
        if self.telemetry is not None:
            truth = self.driver.ground_truth() if self._record_truth else None
            fault = self.supervisor.fault_reason if state == FAULT else None
            self.telemetry.record(t, r, alpha, beta, self.controller.alpha_dot_hat,
                                  self.controller.beta_dot_hat, u, state, late * 1e6, compute_us, truth, fault)
        if self.summary is not None:
            self.summary.add(t_ref, r, alpha, beta, u, balancing, saturated, state == FAULT)

    def _note_overrun(self, t: float, missed: int) -> None:
        self.overruns += missed
        self.consecutive_late += 1
        if self._on_overrun is not None:
            self._on_overrun(t, missed)
        if self.consecutive_late >= self.max_consecutive_overruns:
            self.supervisor.fault(t, f"overrun: {self.consecutive_late} late ticks in a row "
                                     f"({self.overruns} periods missed in all)")

    def _final_tick(self, t: float) -> None:
        """Stop: 0 V on the motor, then one last row with u = 0 and state `stopped`."""
        wall_started = time.perf_counter()
        self.driver.safe_off()  # first: nothing below may stand between the stop and 0 V
        self.supervisor.stop(self.stop_reason or "stopped")
        try:
            alpha, beta = self.driver.read()
        except Exception:  # noqa: BLE001 - the last row is best effort; an earlier error is what matters
            alpha = beta = math.nan
        self._record(t, self.r, alpha, beta, 0.0, 0.0, wall_started, None, False, False)
