"""Settings of the simulated driver (config `driver.sim`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal, Optional

from furuta.parameters import FurutaParameters

FAULT_KINDS = ("read_error", "write_error", "nan", "encoder_jump", "frozen_encoder", "frozen_pendulum_encoder",
               "disconnect", "stuck_output")


@dataclass(frozen=True)
class DisturbanceConfig:
    """A voltage disturbance added at the plant input (paper Section 4.2.2).

    sine: amplitude * sin(2 pi frequency t); random: a uniform value in [-amplitude, amplitude]
    drawn anew `frequency` times a second from the driver's seed.
    """

    kind: Literal["sine", "random"]
    amplitude: float = field(metadata={"non_negative": True})
    frequency: float = field(metadata={"positive": True})


@dataclass(frozen=True)
class FaultConfig:
    """An injected fault: from `at` seconds (plant time) on, the driver misbehaves as `kind` says."""

    at: float = field(metadata={"non_negative": True})
    kind: Literal[FAULT_KINDS]  # type: ignore[valid-type]  # the one list of injectable faults


@dataclass(frozen=True)
class PushConfig:
    """A push on the pendulum: `torque` N m about its joint from `at` s (plant time) for `duration` s."""

    at: float = field(metadata={"non_negative": True})
    torque: float
    duration: float = field(metadata={"positive": True})


@dataclass(frozen=True)
class FrictionConfig:
    """Dry friction of the simulated rig's joints, N m (furuta/friction.py: how it sticks)."""

    arm_coulomb: float = field(default=0.0, metadata={"non_negative": True})
    pendulum_coulomb: float = field(default=0.0, metadata={"non_negative": True})
    # break-away torque of the arm at rest; default arm_coulomb; must not be below it
    arm_stiction: Optional[float] = field(default=None, metadata={"non_negative": True})


@dataclass(frozen=True)
class AmplifierConfig:
    """The simulated amplifier between the driver's output and the motor:
    motor volts = gain * (u shrunk by `deadband` towards 0, 0 inside it) + offset."""

    deadband: float = field(default=0.0, metadata={"non_negative": True})
    gain: float = field(default=1.0, metadata={"positive": True})
    offset: float = 0.0


@dataclass(frozen=True)
class SimConfig:
    """The simulated plant: integration, sensors, the hand that holds the pendulum, faults."""

    # The simulated rig's true parameters; the config loader fills in the top-level `plant:` (what
    # the controller is designed from) when this is not given, so model error is a config edit.
    plant: Optional[FurutaParameters] = None
    # "linear": the plant linearised at the upright (x' = A x + B u), as in the paper's linear
    # simulations (`simulate --plant linear`); "nonlinear": the full Furuta equations.
    dynamics: Literal["nonlinear", "linear"] = "nonlinear"
    realtime: bool = False
    initial_state: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    seed: int = 0
    encoder_counts_per_rev: int = field(default=2048, metadata={"positive": True})
    noise_std: float = field(default=0.0, metadata={"non_negative": True})
    pendulum_offset: float = 0.0  # rad: a mis-set pendulum zero; the upright pendulum reads this
    substeps: int = field(default=4, metadata={"positive": True, "max": 1000})
    # A hand holds the pendulum still until this time, or until the motor first gets a
    # non-zero voltage, whichever comes first (a person lets go when balancing starts).
    held_until: float = field(default=0.0, metadata={"non_negative": True})
    disturbance: Optional[DisturbanceConfig] = None
    friction: Optional[FrictionConfig] = None
    amplifier: Optional[AmplifierConfig] = None
    delay_ticks: int = field(default=0, metadata={"non_negative": True, "max": 1000})  # readings this many periods old
    faults: tuple[FaultConfig, ...] = ()
    pushes: tuple[PushConfig, ...] = ()  # knocks on the pendulum, for tests and demos
