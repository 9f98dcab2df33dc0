"""The amplifier between a commanded voltage and the motor: one definition, used by the sim and
by the identification's model."""

from __future__ import annotations

import math


def amplifier_output(u: float, deadband: float = 0.0, gain: float = 1.0, offset: float = 0.0) -> float:
    """Motor volts for command u: shrunk towards 0 by `deadband` (0 inside it), times `gain`, plus `offset`."""
    return gain * math.copysign(max(abs(u) - deadband, 0.0), u) + offset
