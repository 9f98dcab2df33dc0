"""Shared by the benchmarks: the real `run_simulation`, with every tick kept in memory at full precision.

Two hooks, both outside the loop: `TelemetryWriter` is replaced by an in-memory recorder (the CSV
writer rounds to 6 decimals), and `create_driver` is wrapped only to read the sim plant's clock.
The loop, the driver, the controller and the supervisor are the daemon's own.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from unittest import mock

import rip_daemon.run.session as session_module
from rip_daemon.config import Config, DriverConfig, load_config
from rip_daemon.run.simulate import run_simulation

REPO = Path(__file__).resolve().parent.parent
PAPER_SIM = REPO / "config" / "paper-sim.yaml"


@dataclass
class Trajectory:
    """One row per loop tick (the last one is the loop's final 0 V row)."""

    t: list[float] = field(default_factory=list)
    r: list[float] = field(default_factory=list)
    alpha: list[float] = field(default_factory=list)      # encoder readings, as the controller saw them
    beta: list[float] = field(default_factory=list)
    u: list[float] = field(default_factory=list)
    state: list[str] = field(default_factory=list)
    truth: list[tuple[float, float, float, float]] = field(default_factory=list)  # plant state at t
    plant_t: list[float] = field(default_factory=list)    # the sim plant's own clock at t


class _Recorder:
    """Stands in for TelemetryWriter: same start/record/close/rows surface, rows kept in lists."""

    def __init__(self, trajectory: Trajectory, drivers: list[Any]) -> None:
        self._tr = trajectory
        self._drivers = drivers
        self.rows = 0

    def start(self) -> None:
        """Nothing to rotate: the rows stay in memory."""

    def record(self, t: float, r: float, alpha: float, beta: float, ad_hat: float, bd_hat: float,
               u: float, state: str, latency_us: float, compute_us: float,
               truth: tuple[float, float, float, float] | None, fault: str | None = None) -> None:
        """Keep one tick."""
        tr = self._tr
        tr.t.append(t)
        tr.r.append(r)
        tr.alpha.append(alpha)
        tr.beta.append(beta)
        tr.u.append(u)
        tr.state.append(state)
        tr.truth.append(truth)
        tr.plant_t.append(self._drivers[-1].plant_time)
        self.rows += 1

    def close(self) -> None:
        """Nothing to flush."""


def recorded_simulation(config: Config) -> tuple[dict[str, Any], Trajectory]:
    """`run_simulation(config)` (the real lockstep loop) and its full-precision trajectory."""
    trajectory = Trajectory()
    drivers: list[Any] = []
    real_create = session_module.create_driver

    def create(kind: str, settings: object, context: Any) -> Any:
        driver = real_create(kind, settings, context)
        drivers.append(driver)
        return driver

    with mock.patch.object(session_module, "create_driver", create), \
            mock.patch.object(session_module, "TelemetryWriter", lambda _path, **_kw: _Recorder(trajectory, drivers)):
        result = run_simulation(config, telemetry_path="<memory>")
    return result, trajectory


def with_encoder_counts(config: Config, counts: int) -> Config:
    """The same config with `driver.sim.encoder_counts_per_rev` replaced."""
    sim = dataclasses.replace(config.driver.sections["sim"], encoder_counts_per_rev=int(counts))
    sections = dict(config.driver.sections, sim=sim)
    return dataclasses.replace(config, driver=DriverConfig(kind="sim", sections=sections))


def estimator_gain(design: Any) -> Any:
    """The gain of x_b = eta + L y that the discrete controller uses (Design.L_d where it exists)."""
    return getattr(design, "L_d", design.L)


def load(path: str | Path = PAPER_SIM) -> Config:
    """The checked config at `path`."""
    return load_config(path)
