"""One run, assembled and run the same way for `start`, `simulate`, tests and benchmarks.

`build_session` turns a checked config into design, driver, controller, supervisor and loop
(nothing opened yet); `Session.run` opens the driver (at 0 V), runs the loop and, whatever
happens, writes 0 V, closes the driver and then the telemetry file.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Callable, Literal, Optional, Sequence

import numpy as np

from furuta import FurutaDynamics
from furuta.linear import ModelError, checked_linearise
from hal import Driver, DriverContext, create_driver, driver_config_class
from hal.errors import first_line
from rip_daemon.config import Config, DriverConfig, with_sim_truth
from rip_daemon.control.design import Design, build_design
from rip_daemon.control.compensation import Compensation
from rip_daemon.control.interface import Controller
from rip_daemon.control.modes import SwingUpController
from rip_daemon.control.observer_lqr import ObserverLqrController
from rip_daemon.control.swing_energy import energy_margin_problem
from rip_daemon.control.swing_catch import CatchRegion
from rip_daemon.control.swing_up import EnergyPump, SwingObserver
from rip_daemon.control.reference import MovePlanner, Reference, StepSchedule
from rip_daemon.errors import ConfigError, DesignError
from rip_daemon.reports.summary import RunSummary
from rip_daemon.run.clock import Clock, VirtualClock
from rip_daemon.control.plan_worker import InlinePlans, PlanWorker
from rip_daemon.run.loop import ControlLoop, Service
from rip_daemon.safety.pendulum_check import FrozenPendulumCheck, PendulumEquation
from rip_daemon.safety.stall import StallRule
from rip_daemon.safety.supervisor import FaultSeen, StateChange, Supervisor
from rip_daemon.service.telemetry import TelemetryWriter
from rip_daemon.service.telemetry_mcap import McapTelemetryWriter

PlantKind = Literal["nonlinear", "linear"]
ControllerFactory = Callable[[Design, float], Controller]  # (design, voltage limit) -> controller


def design_from_config(config: Config) -> Design:
    """The full design the config asks for; raises DesignError when it is unusable."""
    ctl = config.controller
    try:
        a, b = checked_linearise(config.plant)
    except ModelError as exc:
        raise DesignError("plant", str(exc)) from None
    try:
        return build_design(
            a, b, period_s=config.period_s,
            q=config.q_matrix() if ctl.lqr is not None else None,
            r=ctl.lqr.R if ctl.lqr is not None else None,
            k=ctl.K, poles=ctl.observer.poles, l_given=ctl.observer.L,
            discretisation=ctl.observer.discretisation,
            integral_weight=ctl.integral.weight if ctl.integral is not None else None,
            disturbance_pole=ctl.compensation.disturbance_pole if ctl.compensation is not None else None,
            input_delay_s=ctl.input_delay_s)
    except DesignError:
        raise
    except (np.linalg.LinAlgError, ValueError, ZeroDivisionError, OverflowError) as exc:
        raise DesignError("controller", f"the design failed numerically ({type(exc).__name__}: "
                                        f"{first_line(exc, 80) if str(exc).strip() else 'no detail'})") from None


def with_input_delay(config: Config, seconds: float) -> Config:
    """The same config designed for a write that takes effect `seconds` after its reading (a
    driver's measured I/O delay): `controller.input_delay_s` replaced, checked as the loader does."""
    if not (math.isfinite(seconds) and 0.0 <= seconds <= 1.0):
        raise ConfigError("controller.input_delay_s", f"expected a delay between 0 and 1 s, got {seconds!r}")
    return dataclasses.replace(config, controller=dataclasses.replace(config.controller, input_delay_s=float(seconds)))


def with_sim_driver(config: Config, initial_state: Optional[Sequence[float]] = None,
                    dynamics: Optional[PlantKind] = None) -> Config:
    """The same config on the simulated driver, free from t = 0 (no hand holding the pendulum),
    as the paper's simulations are; optionally from another initial state, or on the linear
    plant (`dynamics`; None keeps `driver.sim.dynamics`)."""
    sim = config.driver.sections.get("sim") or driver_config_class("sim")()
    changes: dict = {"held_until": 0.0}
    if dynamics is not None:
        changes["dynamics"] = dynamics
    if initial_state is not None:
        changes["initial_state"] = tuple(float(v) for v in initial_state)
    sim = with_sim_truth(dataclasses.replace(sim, **changes), config.plant)
    sections = dict(config.driver.sections, sim=sim)
    return dataclasses.replace(config, driver=DriverConfig(kind="sim", sections=sections))


def default_duration(config: Config) -> float:
    """Long enough to see every step settle and every sim push recovered from: the last of them
    plus 10 s (10 s without any)."""
    times = [s.at for s in config.reference.steps]
    sim = config.driver.sections.get("sim")
    if sim is not None:
        times += [p.at + p.duration for p in sim.pushes]
    return (max(times) + 10.0) if times else 10.0


@dataclass
class Session:
    """Everything one run needs, built but with the driver not yet opened."""

    config: Config
    design: Design
    loop: ControlLoop

    @property
    def driver(self) -> Driver:
        return self.loop.driver

    def run(self, duration: Optional[float] = None, *,
            on_open: Callable[["Session"], None] | None = None) -> str:
        """Open the driver at 0 V, call `on_open`, run the loop; returns why the run ended.

        Whatever happens (stop, fault, exception, an open that fails), the driver ends at 0 V
        and closed, what went wrong closing it goes to the loop (`ControlLoop.driver_closed`: a
        driver fault), and only then is the telemetry file finished: no row is lost.
        """
        opened = False
        try:
            with self.driver:
                opened = True
                if self.loop.telemetry is not None:
                    self.loop.telemetry.start()  # only now is an earlier file at the path rotated away
                if on_open is not None:
                    on_open(self)
                if self.loop.reference.plans is not None:
                    self.loop.reference.plans.start()  # the plan worker's thread, before the first tick
                return self.loop.run(duration)
        finally:
            plans = self.loop.reference.plans
            if plans is not None:
                plans.close()
            if opened:
                self.loop.driver_closed(self.driver.close_error)
            if self.loop.telemetry is not None:
                self.loop.telemetry.close()


def _pendulum_check(design: Design, config: Config) -> Optional[FrozenPendulumCheck]:
    """The model-based frozen-pendulum check for this design (None if the model has no arm input)."""
    equation = PendulumEquation.from_model(design.A, design.B)
    if equation is None:
        return None
    return FrozenPendulumCheck(equation, config.period_s, max_window_s=config.limits.frozen_time)


def _arm_may_stick(config: Config) -> bool:
    """Whether the config says the arm has dry friction or a deadband that can hold it still (the
    compensation's): the frozen-pendulum count rule then allows for a stuck arm."""
    comp = config.controller.compensation
    return comp is not None and (comp.deadband > 0.0 or comp.coulomb > 0.0)


def default_controller(config: Config, design: Design) -> Controller:
    """The observer + LQR, behind the swing-up mode manager when `controller.swing_up` is set."""
    ctl, limits = config.controller, config.limits
    balance = ObserverLqrController(design, limits.voltage, compensation=ctl.compensation)
    if ctl.swing_up is None:
        return balance
    # the pump gets the configured feedforward only: the rest threshold and the learning are the
    # balancing law's (a pump is never holding still)
    compensation = Compensation(dataclasses.replace(ctl.compensation, rest_threshold=0.0, adapt_rate=None)) \
        if ctl.compensation is not None else None
    pump = EnergyPump(ctl.swing_up, config.plant, limits.voltage, limits.arm_angle, compensation)
    return SwingUpController(balance, pump, SwingObserver(config.plant, config.period_s))


def catch_check(config: Config, design: Design, controller: Controller) -> Optional[Callable[[float, float], bool]]:
    """The supervisor's catch region for this controller: (alpha, beta) readings with the swing
    observer's rates (its prediction for this tick) -> catchable. None without the swing-up
    mode manager (another law's estimates are not known here: the energy rule alone)."""
    if not isinstance(controller, SwingUpController):
        return None
    region = CatchRegion(config.plant, design.K.ravel(), config.period_s, config.limits.voltage,
                         config.limits.pendulum_angle)
    rates = controller.rates
    # at the catch a shaped reference starts where the arm is (reference.py brings it back
    # after); a raw one holds the schedule's level at reference time 0
    level = None if config.reference.shaping.kind != "none" else StepSchedule(config.reference.steps)(0.0)

    def check(alpha: float, beta: float) -> bool:
        x = rates.x
        return region(0.0 if level is None else alpha - level, beta, x[2], x[3])

    return check


def build_session(config: Config, clock: Clock, *, engage_at_once: bool = False,
                  telemetry_path: Optional[str] = None, summary_window_end: float = math.inf,
                  services: Sequence[Service] = (), on_state_change: StateChange | None = None,
                  on_fault: FaultSeen | None = None,
                  on_overrun: Callable[[float, int], None] | None = None,
                  design: Optional[Design] = None, telemetry_label: str = "telemetry.path",
                  controller_factory: Optional[ControllerFactory] = None) -> Session:
    """Build design, controller, supervisor, driver and loop from a checked config.

    `controller_factory` puts another control law (any `Controller`) in the loop instead of
    the observer + LQR; the experiments use it to compare velocity estimators.
    """
    design = design or design_from_config(config)
    limit = config.limits.voltage
    swing = config.controller.swing_up
    problem = energy_margin_problem(swing)  # also checked at load; here for a config made in code
    if problem is not None:
        raise ConfigError("controller.swing_up.energy_margin", problem)
    if (config.controller.swing_up is not None and config.driver.kind == "sim"
            and config.driver.settings.dynamics == "linear"):
        raise ConfigError("driver.sim.dynamics", "controller.swing_up needs the nonlinear plant: the linear one is "
                                                 "only the upright's neighbourhood (drop --plant linear)")
    context = DriverContext(clock=clock.now, voltage_limit=limit, period_s=config.period_s)
    driver = create_driver(config.driver.kind, config.driver.settings, context)
    schedule = StepSchedule(config.reference.steps)
    shaping = config.reference.shaping
    planner = MovePlanner(design.A, design.B, config.period_s, shaping) if shaping.kind != "none" else None
    # plans are made off the tick: on a thread on the wall clock; in lockstep at the next tick's
    # check, in the loop's thread (deterministic); the worker's poll runs last, after the tick
    plans = (InlinePlans() if isinstance(clock, VirtualClock) else PlanWorker()) if planner is not None else None
    if controller_factory is None:
        controller = default_controller(config, design)
    else:
        controller = controller_factory(design, limit)
    may_stick = _arm_may_stick(config)
    supervisor = Supervisor(config.limits, config.period_s, engage_at_once=engage_at_once,
                            max_consecutive_overruns=config.loop.max_consecutive_overruns,
                            stall_rule=StallRule.from_model(design.A, design.B, limit, config.limits.engage_angle,
                                                            config.loop.max_stall_s),
                            on_change=on_state_change, on_fault=on_fault,
                            pendulum_check=_pendulum_check(design, config),
                            swing_up=config.controller.swing_up,
                            pendulum_energy=FurutaDynamics(config.plant).pendulum_energy,
                            arm_may_stick=may_stick,
                            # the configured deadband, where a breakaway ramp starts (not the learnt one)
                            arm_deadband=config.controller.compensation.deadband if may_stick else 0.0,
                            catch_region=catch_check(config, design, controller))
    telemetry = None
    if telemetry_path:
        try:
            writer = McapTelemetryWriter if str(telemetry_path).endswith(".mcap") else TelemetryWriter
            telemetry = writer(telemetry_path, keep=config.telemetry.keep)  # claims the path (lock)
        except OSError as exc:
            raise ConfigError(telemetry_label, f"cannot write {telemetry_path} ({exc.strerror or exc})") from None
    loop = ControlLoop(driver=driver, controller=controller, schedule=schedule, supervisor=supervisor,
                       clock=clock, period_s=config.period_s, telemetry=telemetry,
                       summary=RunSummary(schedule, config.period_s, window_end=summary_window_end,
                                          fall_angle=config.limits.pendulum_angle),
                       services=list(services) + ([plans] if plans is not None else []), on_overrun=on_overrun,
                       reference=Reference(schedule, planner, plans))
    return Session(config=config, design=design, loop=loop)
