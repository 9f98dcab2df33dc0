"""Settings of the RoboClaw driver (config `driver.roboclaw`); imports no serial library."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal, Optional


@dataclass(frozen=True)
class RoboclawConfig:
    """Packet-serial link to one RoboClaw; the motor is M1, the encoders are EN1 (arm), EN2."""

    port: str                                   # e.g. /dev/ttyACM0 or /dev/rip-roboclaw
    baudrate: int = field(default=115200, metadata={"positive": True})
    address: int = field(default=128, metadata={"min": 128, "max": 135})
    counts_per_rev: int = field(default=2048, metadata={"positive": True})
    arm_sign: Literal[1, -1] = 1
    pendulum_sign: Literal[1, -1] = 1
    pendulum_zero: Literal["down", "up"] = "down"
    supply_voltage: Optional[float] = field(default=None, metadata={"positive": True})  # None: read cmd 24
    timeout_ms: int = field(default=100, metadata={"positive": True, "max": 25500})
    max_failed_ticks: int = field(default=3, metadata={"positive": True})
    # Added for issue 4 (defaults keep older configs valid):
    motor_sign: Literal[1, -1] = 1              # -1 when positive duty turns the arm towards negative alpha
    zero_at_open: Literal["arm", "both", "none"] = "arm"  # which encoders read 0 where they are at open
    # Wall-clock time one tick's encoder read / duty write may take, retries included, as a share
    # of the loop period; on a rig keep read_budget + write_budget below 1 (open warns otherwise).
    read_budget: float = field(default=0.5, metadata={"positive": True, "max": 100})
    write_budget: float = field(default=0.3, metadata={"positive": True, "max": 100})
    # Added for the device's health (issue "RoboClaw health"): while running, the error status
    # (command 90) and the main battery (command 24) are read at these intervals, one read at most a
    # tick, in what is left of that tick's read + write budgets. A status error bit is a fault
    # within 0.25 s; so is a status that cannot be read for 0.2 s.
    status_period_ms: int = field(default=50, metadata={"min": 5, "max": 150})
    battery_period_ms: int = field(default=200, metadata={"min": 5, "max": 60000})  # not read with supply_voltage
    status_width: Literal["auto", 32, 16] = "auto"  # command 90's word: auto tells them apart at open
