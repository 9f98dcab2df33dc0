"""The rig's parameters in SI units (config `plant:`, and `driver.sim.plant` for the simulated truth).

Defaults are Table 1 of the paper. The field metadata holds the bounds the config loader checks.
"""

from __future__ import annotations

from dataclasses import dataclass, field

_POSITIVE = {"positive": True}
_NON_NEGATIVE = {"non_negative": True}


@dataclass(frozen=True)
class FurutaParameters:
    """Plant parameters in SI units (config `plant:`); defaults are the paper's Table 1."""

    arm_mass: float = field(default=0.095, metadata=_POSITIVE)
    pendulum_mass: float = field(default=0.024, metadata=_POSITIVE)
    arm_length: float = field(default=0.085, metadata=_POSITIVE)
    pendulum_length: float = field(default=0.129, metadata=_POSITIVE)
    arm_friction: float = field(default=0.0015, metadata=_NON_NEGATIVE)
    pendulum_damping: float = field(default=0.0005, metadata=_NON_NEGATIVE)
    torque_constant: float = field(default=0.042, metadata=_POSITIVE)
    back_emf_constant: float = field(default=0.042, metadata=_POSITIVE)
    armature_resistance: float = field(default=8.4, metadata=_POSITIVE)
    gravity: float = field(default=9.8, metadata=_POSITIVE)
