"""Hardware abstraction layer: a lazy registry of rotary-pendulum drivers.

Importing `hal` or the sim driver never imports nidaqmx or pyserial: each backend module is
imported only when its kind is asked for. The HAL never imports `rip_daemon`.
"""

from __future__ import annotations

import importlib

from hal.base import Driver, DriverContext, TruthSource, clamp_voltage
from hal.errors import (DriverConfigError, DriverIOError, DriverOpenError, HalError, ReadingMissed,
                        SettingError, first_line)

# kind -> (module with the driver class, driver class name, config dataclass name)
_BACKENDS: dict[str, tuple[str, str, str, str]] = {
    "sim": ("hal.sim.driver", "SimDriver", "hal.sim.config", "SimConfig"),
    "qnet": ("hal.qnet.driver", "QnetDriver", "hal.qnet.config", "QnetConfig"),
    "roboclaw": ("hal.roboclaw.driver", "RoboclawDriver", "hal.roboclaw.config", "RoboclawConfig"),
}

DRIVER_KINDS: tuple[str, ...] = tuple(_BACKENDS)


def driver_config_class(kind: str) -> type:
    """The dataclass describing `driver.<kind>` settings (imports no device library)."""
    _, _, module, name = _BACKENDS[kind]
    return getattr(importlib.import_module(module), name)


def driver_class(kind: str) -> type[Driver]:
    """The driver class for `kind`, imported on first use."""
    module, name, _, _ = _BACKENDS[kind]
    return getattr(importlib.import_module(module), name)


def create_driver(kind: str, config: object, context: DriverContext) -> Driver:
    """Build (not open) the driver of `kind` with its config section and the shared context."""
    return driver_class(kind)(config, context)


__all__ = [
    "DRIVER_KINDS", "Driver", "DriverConfigError", "DriverContext", "DriverIOError",
    "DriverOpenError", "HalError", "ReadingMissed", "SettingError", "TruthSource", "clamp_voltage", "create_driver",
    "driver_class", "driver_config_class", "first_line",
]
