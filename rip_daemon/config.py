"""The YAML config: read (rip_daemon/config_yaml.py), validated by pydantic against the sections'
dataclasses (rip_daemon/config_sections.py), then checked by the rules that tie keys together,
and returned as frozen dataclasses.

Every problem raises ConfigError naming the key path, e.g.
`controller.lqr.Q: expected 4 numbers, got 3`; the CLI prints it on one line and exits 2. The
document's own errors come first (in document order), then these rules, in the order below.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from furuta.parameters import FurutaParameters
from hal import DRIVER_KINDS, driver_config_class
from rip_daemon.config_sections import (CompensationConfig, ConfigFile, ControlConfig, ControllerConfig,
                                        IntegralConfig, LimitsConfig, LoopConfig, LqrConfig, ObserverConfig, QDiagonal,
                                        QMatrix, RealtimeConfig, ReferenceConfig, ShapingConfig, SwingUpConfig,
                                        TelemetryConfig)
from rip_daemon.config_yaml import parse_yaml
from rip_daemon.control.swing_energy import energy_margin_problem
from rip_daemon.errors import ConfigError
from rip_daemon.paths import in_user_dir  # relative telemetry and socket paths: the user's own folders
from rip_daemon.schema import validate
from rip_daemon.service.live import parse_host_port

MAX_CONFIG_BYTES = 1 << 20


@dataclass(frozen=True)
class DriverConfig:
    """`kind` picks the backend; `sections` holds the dataclass of each backend section given."""

    kind: str                                     # one of hal.DRIVER_KINDS
    sections: dict = field(default_factory=dict)

    @property
    def settings(self) -> Any:
        """The dataclass of the chosen backend's section."""
        return self.sections[self.kind]


@dataclass(frozen=True)
class Config:
    """A checked config file (rip_daemon/config_sections.py's ConfigFile, its driver gathered), and
    where it was read from."""

    plant: FurutaParameters
    controller: ControllerConfig
    limits: LimitsConfig
    driver: DriverConfig
    loop: LoopConfig = LoopConfig()
    reference: ReferenceConfig = ReferenceConfig()
    telemetry: TelemetryConfig = TelemetryConfig()
    control: ControlConfig = ControlConfig()
    source: str = "<memory>"

    @property
    def period_s(self) -> float:
        return 1.0 / self.loop.rate_hz

    def q_matrix(self) -> np.ndarray:
        return _q_matrix(self.controller.lqr.Q)


def load_config(path: str | Path) -> Config:
    """Read and check a config file; raises ConfigError for anything wrong with it."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ConfigError(str(path), f"cannot read the config file ({exc.strerror or exc})") from None
    if len(raw) > MAX_CONFIG_BYTES:
        raise ConfigError(str(path), f"config file is larger than {MAX_CONFIG_BYTES} bytes")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(str(path), f"not UTF-8 text (byte {exc.start})") from None
    return parse_config(text, source=str(path))


def parse_config(text: str, source: str = "<memory>") -> Config:
    """Parse YAML text into a checked Config; a key given twice is an error naming its path."""
    return config_from_data(parse_yaml(text), source)


def config_from_data(data: Any, source: str = "<memory>") -> Config:
    """Check an already parsed YAML document."""
    if not isinstance(data, dict):
        raise ConfigError("config", "the top level must be a mapping of sections")
    checked: ConfigFile = validate(ConfigFile, data)
    _check_controller(checked.controller)
    _check_limits(checked.limits, checked.controller.swing_up)
    _check_telemetry(checked.telemetry)
    _check_loop(checked.loop)
    telemetry = dataclasses.replace(checked.telemetry, path=checked.telemetry.path and in_user_dir(checked.telemetry.path, "telemetry"))
    control = dataclasses.replace(checked.control, socket=in_user_dir(checked.control.socket, "socket"))
    return Config(plant=checked.plant, controller=checked.controller, limits=checked.limits,
                  driver=_driver(checked.driver, checked.plant), loop=checked.loop, reference=checked.reference,
                  telemetry=telemetry, control=control, source=source)


def _driver(section: Any, plant: FurutaParameters) -> DriverConfig:
    """The DriverSection as a DriverConfig: the sections given, and the chosen one's (its defaults if left out)."""
    sections = {kind: getattr(section, kind) for kind in DRIVER_KINDS if getattr(section, kind) is not None}
    if section.kind not in sections:
        sections[section.kind] = validate(driver_config_class(section.kind), {}, f"driver.{section.kind}")
    if "sim" in sections:
        sections["sim"] = with_sim_truth(sections["sim"], plant)
    return DriverConfig(kind=section.kind, sections=sections)


def _check_controller(cfg: ControllerConfig) -> None:
    if (cfg.lqr is None) == (cfg.K is None):
        raise ConfigError("controller", "give exactly one of controller.lqr {Q, R} and controller.K")
    if cfg.integral is not None and cfg.lqr is None:
        raise ConfigError("controller.integral", "needs controller.lqr {Q, R}: its gains come from the "
                                                 "Riccati equation of the plant augmented with the integral")
    if cfg.input_delay_s > 0.0 and cfg.lqr is None:
        raise ConfigError("controller.input_delay_s", "needs controller.lqr {Q, R}: the delay-aware gain is the "
                                                      "LQR of the delayed plant, and a K given verbatim has no weights")
    if cfg.lqr is not None:
        _q_matrix(cfg.lqr.Q)
    if (cfg.observer.poles is None) == (cfg.observer.L is None):
        raise ConfigError("controller.observer", "give exactly one of observer.poles and observer.L")
    if cfg.observer.poles is not None:
        for i, p in enumerate(cfg.observer.poles):
            if p >= 0:
                raise ConfigError(f"controller.observer.poles[{i}]", f"must be negative (a stable pole), got {p:g}")
    pole = cfg.compensation.disturbance_pole if cfg.compensation is not None else None
    if pole is not None:
        if not pole < 0:
            raise ConfigError("controller.compensation.disturbance_pole", f"must be negative (a stable pole), got {pole:g}")
        if cfg.observer.poles is None:
            raise ConfigError("controller.compensation.disturbance_pole",
                              "needs controller.observer.poles: the observer is designed anew with the disturbance")
        if cfg.observer.discretisation != "exact":
            raise ConfigError("controller.compensation.disturbance_pole",
                              "works with controller.observer.discretisation: exact only (the observer with the "
                              "disturbance is designed on the sampled plant)")
    if cfg.compensation is not None and cfg.compensation.adapt_rate is not None and pole is None:
        raise ConfigError("controller.compensation.adapt_rate",
                          "needs controller.compensation.disturbance_pole: it learns from the disturbance estimate")


# s: the shortest breakaway-probe wait taken; a balanced pendulum on a frictional rig holds both
# counts still for a few periods to a few hundred milliseconds (docs/design.md)
STUCK_ARM_PROBE_MIN_S = 0.1


def _check_limits(limits: LimitsConfig, swing: SwingUpConfig | None) -> None:
    if limits.engage_angle >= limits.pendulum_angle:
        raise ConfigError("limits.engage_angle", "must be smaller than limits.pendulum_angle")
    if 0.0 < limits.stuck_arm_probe < STUCK_ARM_PROBE_MIN_S:
        raise ConfigError("limits.stuck_arm_probe",
                          f"is {limits.stuck_arm_probe:g} s: 0 (off) or at least {STUCK_ARM_PROBE_MIN_S:g} s (a "
                          "shorter wait would kick the arm on most still stretches of a normal hold)")
    margin_problem = energy_margin_problem(swing)
    if margin_problem is not None:
        raise ConfigError("controller.swing_up.energy_margin", margin_problem)
    if swing is not None and swing.catch_angle >= limits.pendulum_angle:
        raise ConfigError("controller.swing_up.catch_angle",
                          f"must be smaller than limits.pendulum_angle ({limits.pendulum_angle:g}): the gap "
                          "between them is the hysteresis that keeps catch and fall from chattering")


def _check_loop(loop: LoopConfig) -> None:
    period_us = 1e6 / loop.rate_hz
    if loop.realtime.spin_us > 0.5 * period_us:
        raise ConfigError("loop.realtime.spin_us", f"is {loop.realtime.spin_us:g} us, more than half the period "
                          f"({period_us:g} us at loop.rate_hz {loop.rate_hz:g}): the loop would spend it reading the clock")


def _check_telemetry(telemetry: TelemetryConfig) -> None:
    if telemetry.path and (telemetry.path.endswith(".mcap")) != (telemetry.format == "mcap"):
        raise ConfigError("telemetry.format", f"is {telemetry.format}, but telemetry.path {telemetry.path} "
                                              f"{'ends' if telemetry.path.endswith('.mcap') else 'does not end'} in .mcap")
    if telemetry.live is not None and telemetry.live.udp is not None:
        try:
            parse_host_port(telemetry.live.udp)
        except ValueError as exc:
            key, _, why = str(exc).partition(": ")
            raise ConfigError(key, why) from None


def _q_matrix(q: Any) -> np.ndarray:
    """Q as a 4x4 matrix: from 4 numbers (its diagonal) or a symmetric 4x4 matrix, positive semi-definite."""
    path = "controller.lqr.Q"
    if not isinstance(q, list):
        raise ConfigError(path, "expected 4 numbers (the diagonal) or a 4x4 matrix")
    if q and all(isinstance(row, list) for row in q):
        if len(q) != 4 or any(len(row) != 4 for row in q):
            raise ConfigError(path, "a matrix Q must be 4x4")
        m = np.array(validate(QMatrix, q, path))
        if not np.allclose(m, m.T, atol=1e-12):
            raise ConfigError(path, "must be symmetric")
    else:
        m = np.diag(validate(QDiagonal, q, path))
    smallest = float(np.linalg.eigvalsh(m).min())
    if smallest < -1e-12:
        raise ConfigError(path, f"must be positive semi-definite (smallest eigenvalue {smallest:.4g})")
    return m


def with_sim_truth(sim: Any, plant: FurutaParameters) -> Any:
    """The sim section with its true plant filled in: `driver.sim.plant`, else the design's `plant:`."""
    return sim if sim.plant is not None else dataclasses.replace(sim, plant=plant)


__all__ = ["CompensationConfig", "Config", "ConfigFile", "ControlConfig", "ControllerConfig", "DriverConfig",
           "IntegralConfig", "LimitsConfig", "LoopConfig", "LqrConfig", "MAX_CONFIG_BYTES", "ObserverConfig",
           "RealtimeConfig", "ReferenceConfig", "ShapingConfig", "SwingUpConfig", "TelemetryConfig", "config_from_data",
           "load_config", "parse_config", "with_sim_truth"]
