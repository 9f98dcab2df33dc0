"""Assembly: config -> design -> controller, supervisor, driver and loop, for simulate and start."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Callable, Literal, Optional, Sequence

from hal import DriverContext, create_driver
from hal.errors import first_line
from hal.sim.config import SimConfig
from rip_daemon.run.clock import Clock
from rip_daemon.config import Config, DriverConfig
from rip_daemon.control.observer_lqr import ObserverLqrController
import numpy as np

from rip_daemon.control.design import Design, build_design
from rip_daemon.errors import DesignError
from rip_daemon.run.loop import ControlLoop, Service
from furuta.linear import linearise
from rip_daemon.control.reference import StepSchedule
from rip_daemon.schema import ConfigError
from rip_daemon.reports.summary import RunSummary
from rip_daemon.safety.supervisor import Supervisor
from rip_daemon.service.telemetry import TelemetryWriter

PlantKind = Literal["nonlinear", "linear"]


def design_from_config(config: Config) -> Design:
    """The full design the config asks for; raises DesignError when it is unusable."""
    ctl = config.controller
    with np.errstate(all="ignore"):
        try:
            a, b = linearise(config.plant)
        except (ZeroDivisionError, OverflowError):
            raise DesignError("plant", "these parameters give no finite linear model") from None
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise DesignError("plant", "these parameters give no finite linear model")
    try:
        return _build(config, a, b, ctl)
    except DesignError:
        raise
    except (np.linalg.LinAlgError, ValueError, ZeroDivisionError, OverflowError) as exc:
        raise DesignError("controller", f"the design failed numerically ({type(exc).__name__}: "
                                        f"{first_line(exc, 80) if str(exc).strip() else 'no detail'})") from None


def _build(config: Config, a, b, ctl) -> Design:
    return build_design(
        a, b, period_s=config.period_s,
        q=config.q_matrix() if ctl.lqr is not None else None,
        r=ctl.lqr.R if ctl.lqr is not None else None,
        k=ctl.K, poles=ctl.observer.poles, l_given=ctl.observer.L,
        discretisation=ctl.observer.discretisation)


def with_sim_driver(config: Config, initial_state: Optional[Sequence[float]] = None) -> Config:
    """The same config on the simulated driver, free from t = 0 (no hand holding the pendulum),
    as the paper's simulations are; optionally from another initial state."""
    sim = config.driver.sections.get("sim") or SimConfig()
    sim = dataclasses.replace(sim, held_until=0.0)
    if initial_state is not None:
        sim = dataclasses.replace(sim, initial_state=tuple(float(v) for v in initial_state))
    sections = dict(config.driver.sections, sim=sim)
    return dataclasses.replace(config, driver=DriverConfig(kind="sim", sections=sections))


def default_duration(config: Config) -> float:
    """Long enough to see every step settle: the last step plus 10 s (10 s without steps)."""
    steps = config.reference.steps
    return (max(s.at for s in steps) + 10.0) if steps else 10.0


@dataclass
class Session:
    """Everything one run needs, built but with the driver not yet opened."""

    config: Config
    design: Design
    loop: ControlLoop

    @property
    def driver(self):
        return self.loop.driver


def build_session(config: Config, clock: Clock, *, plant: PlantKind = "nonlinear",
                  engage_at_once: bool = False, telemetry_path: Optional[str] = None,
                  summary_window_end: float = math.inf, services: Sequence[Service] = (),
                  on_state_change: Callable[[str, str, str], None] | None = None,
                  on_overrun: Callable[[float, int], None] | None = None,
                  design: Optional[Design] = None, telemetry_label: str = "telemetry.path") -> Session:
    """Build design, controller, supervisor, driver and loop from a checked config."""
    design = design or design_from_config(config)
    limit = config.limits.voltage
    linear_model = (design.A, design.B) if plant == "linear" else None
    context = DriverContext(clock=clock.now, voltage_limit=limit, period_s=config.period_s,
                            plant=config.plant, linear_model=linear_model)
    driver = create_driver(config.driver.kind, config.driver.settings, context)
    schedule = StepSchedule(config.reference.steps)
    supervisor = Supervisor(config.limits, config.period_s, engage_at_once=engage_at_once,
                            on_change=on_state_change)
    telemetry = None
    if telemetry_path:
        try:
            telemetry = TelemetryWriter(telemetry_path)
        except OSError as exc:
            raise ConfigError(telemetry_label, f"cannot write {telemetry_path} ({exc.strerror or exc})") from None
    loop = ControlLoop(driver=driver, controller=ObserverLqrController(design, limit), schedule=schedule,
                       supervisor=supervisor, clock=clock, period_s=config.period_s,
                       max_consecutive_overruns=config.loop.max_consecutive_overruns,
                       telemetry=telemetry,
                       summary=RunSummary(schedule, config.period_s, window_end=summary_window_end),
                       services=services, on_overrun=on_overrun)
    return Session(config=config, design=design, loop=loop)
