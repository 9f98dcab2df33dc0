"""The config file's shape as frozen dataclasses: what the loader accepts (pydantic validates parsed
YAML against `ConfigFile`) and what `rip-daemon schema` describes. The backends' sections live with
their drivers (hal/*/config.py), the plant's in furuta/parameters.py; the rules that tie keys
together, and the Config the rest of the daemon reads, are in rip_daemon/config.py.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Annotated, Literal, Optional, Union

import annotated_types as at
from pydantic import SkipValidation

from furuta.config_types import (LIST, SETTINGS, Flag, Four, Items, NonNegative, NonNegativeWhole, Number, Pair,
                                 Positive, PositiveWhole, Section, Text, required_keys)
from furuta.parameters import FurutaParameters
from hal import DRIVER_KINDS, driver_config_class
from rip_daemon.control.reference import Step
from rip_daemon.errors import DEFAULT_SOCKET
from rip_daemon.service.live import LiveConfig

Angle = Annotated[Positive, at.Le(math.pi)]   # rad, at most half a turn
QDiagonal = Four
QMatrix = Annotated[tuple[Four, Four, Four, Four], LIST]


@dataclass(frozen=True)
class RealtimeConfig(Section):
    """Best-effort real-time setup of the daemon process; each refusal is logged, not fatal."""

    sched_priority: Annotated[NonNegativeWhole, at.Le(99)] = 80  # 0: no SCHED_FIFO
    mlockall: Flag = True
    cpu_affinity: Items[NonNegativeWhole] = ()
    cpu_dma_latency: Flag = True
    gc_freeze: Flag = True
    # us: each wait of the loop sleeps to this long before its deadline, then reads the clock until
    # it (the wake-up latency falls inside; costs this much CPU a period, 2 % of a core at 200 Hz).
    # 0: sleep to the deadline itself
    spin_us: Annotated[NonNegative, at.Le(1000)] = 100.0


@dataclass(frozen=True)
class LoopConfig(Section):
    """The fixed-rate loop."""

    rate_hz: Annotated[Positive, at.Le(10000)] = 200.0
    # Deprecated, honoured when given: this many late ticks in a row latch an overrun fault. The
    # stall rule below replaces it (rip_daemon/safety/stall.py); None: not applied.
    max_consecutive_overruns: Optional[PositiveWhole] = None
    # s: a stall (a tick this late) while driving the motor latches an overrun fault. None: the
    # longest stall after which a balance engaged within limits.engage_angle can still be
    # recovered, ln(z_max / engage_angle) / lambda (0.203 s for the paper's plant): see
    # docs/design.md "Host stalls".
    max_stall_s: Optional[Positive] = None
    realtime: RealtimeConfig = RealtimeConfig()


@dataclass(frozen=True)
class LqrConfig(Section):
    """The LQR weights the gain K is designed from."""

    # 4 numbers (the diagonal) or a 4x4 symmetric matrix, kept as given: rip_daemon/config.py
    # checks its shape, symmetry and definiteness with messages of their own
    Q: SkipValidation[Union[QDiagonal, QMatrix]]
    R: Positive


@dataclass(frozen=True)
class ObserverConfig(Section):
    """The reduced-order observer of the two rates: its poles, or its gain L verbatim."""

    poles: Optional[Pair] = None
    L: Optional[Annotated[tuple[Pair, Pair], LIST]] = None
    discretisation: Literal["exact", "zoh"] = "exact"   # see rip_daemon/control/design.py


@dataclass(frozen=True)
class IntegralConfig(Section):
    """The integral of (alpha - r) as a fifth LQR state (rip_daemon/control/design.py)."""

    weight: Positive  # its Q entry, 1/(rad s)^2


@dataclass(frozen=True)
class CompensationConfig(Section):
    """Feedforward against the amplifier deadband and the arm's Coulomb friction (volts;
    rip_daemon/control/compensation.py)."""

    deadband: NonNegative = 0.0
    coulomb: NonNegative = 0.0
    band: Positive = 0.02  # rad/s: slower than this is at rest
    # 1/s, negative: the observer also estimates a voltage disturbance at the plant input (what
    # the feedforward leaves of the friction and the deadband) and the law cancels it
    disturbance_pole: Optional[Number] = None
    # 1/s: learn the Coulomb and deadband amplitudes online from the part of the disturbance
    # estimate that follows their signs (needs disturbance_pole); each stays within
    # [0, 2x] its configured value and restarts from it on each engagement
    adapt_rate: Optional[Positive] = None
    # V: with the arm at rest, feed nothing forward while |law voltage| is below this (the arm
    # stays stuck and the motor quiet until the law asks for a move); 0 always feeds forward
    rest_threshold: NonNegative = 0.0


@dataclass(frozen=True)
class SwingUpConfig(Section):
    """Energy pumping from hanging to upright, and the catch by the balancing law
    (rip_daemon/control/swing_up.py; units and the law in docs/design.md)."""

    # m/s^2 of arm-tip acceleration per unit of normalised energy error (hanging at rest is -2)
    energy_gain: Positive = 40.0
    max_acceleration: Positive = 4.0   # m/s^2 at the arm tip
    arm_gain: NonNegative = 10.0       # 1/s^2: pulls the arm to its start
    catch_angle: Positive = 0.4        # rad from upright
    # normalised energy pumped to above the upright's, for what the last swing loses on the way up
    energy_margin: Annotated[NonNegative, at.Le(1.0)] = 0.05   # below 0.1: swing_energy.energy_margin_problem
    on_fall: Literal["swing_up", "wait"] = "swing_up"
    max_attempts_per_minute: PositiveWhole = 6
    max_swing_time: Positive = 20.0    # s of pumping without a catch
    # rad from hanging: pumping starts only from a pendulum this close to hanging, nearly still
    start_angle: Angle = 0.2


@dataclass(frozen=True)
class ControllerConfig(Section):
    """Either LQR weights or K verbatim; either observer poles or L verbatim; optional integral
    action and friction/deadband compensation."""

    lqr: Optional[LqrConfig] = None
    K: Optional[Four] = None
    observer: ObserverConfig = ObserverConfig()
    integral: Optional[IntegralConfig] = None
    compensation: Optional[CompensationConfig] = None
    swing_up: Optional[SwingUpConfig] = None
    # s from a reading to its write taking effect at the motor (a driver's I/O, a USB link): the
    # observer and the LQR are designed for the loop with that delay (rip_daemon/control/delay.py);
    # 0 is the paper's design unchanged
    input_delay_s: Annotated[NonNegative, at.Le(1.0)] = 0.0


@dataclass(frozen=True)
class LimitsConfig(Section):
    """Safety limits, in volts, radians and seconds."""

    voltage: Annotated[Positive, at.Le(48)]
    pendulum_angle: Angle
    arm_angle: Positive
    engage_angle: Positive
    engage_hold: NonNegative = 0.5
    engage_still_rate: Positive = 1.0  # rad/s, "held nearly still"
    fall_holdoff: NonNegative = 2.0
    frozen_voltage: Positive = 2.0     # arm must move under this
    # s without a count change. Balancing on the sim held one pendulum count for up to 0.345 s in
    # a simulated hour (benchmarks/frozen_encoder.py); both readings frozen let the pendulum pass
    # 0.6 rad after 0.33-0.69 s. 0.5 s keeps a 1.45x margin over that hold: see docs/design.md.
    frozen_time: Positive = 0.5
    # rad: how far the arm's measured motion may say the pendulum moved while its count stood
    # still (rip_daemon/safety/pendulum_check.py); docs/design.md gives the normal residuals and
    # the detection times this default was chosen from.
    frozen_residual: Positive = 0.005
    # s both counts may stand still while balancing on an arm the compensation says can stick
    # before the voltage is ramped until the arm moves, so that a frozen pendulum encoder shows
    # (rip_daemon/safety/breakaway_probe.py; docs/design.md gives the figures); 0: never, else at
    # least 0.1 s (config.py)
    stuck_arm_probe: NonNegative = 0.2
    max_jump: Positive = 0.5           # rad in one tick


@dataclass(frozen=True)
class ShapingConfig(Section):
    """Each change of the target as a smooth rest-to-rest move with its nominal state and voltage
    fed forward (rip_daemon/control/profiles.py, feedforward.py); `none`: raw steps, as the paper."""

    kind: Literal["none", "min_jerk", "s_curve"] = "none"
    max_velocity: Positive = 7.0        # rad/s of the arm
    max_acceleration: Positive = 10.0   # rad/s^2
    max_jerk: Positive = 200.0          # rad/s^3 (s_curve)


@dataclass(frozen=True)
class ReferenceConfig(Section):
    """The target arm angle: a schedule of steps, and how each change is shaped."""

    steps: Items[Step] = ()
    shaping: ShapingConfig = ShapingConfig()


def _chosen_section_rule() -> dict:
    """For the JSON Schema: a backend with keys that have no default (the RoboClaw's port) needs its
    section when it is the `kind` (the loader validates a section left out as {})."""
    return {"allOf": [{"if": {"properties": {"kind": {"const": kind}}, "required": ["kind"]},
                       "then": {"required": [kind], "properties": {kind: {"type": "object"}}}}
                      for kind in DRIVER_KINDS if required_keys(driver_config_class(kind))]}


# driver: as written in the file (rip_daemon/config.py gathers it into a DriverConfig). Built from the
# registry, so that a new backend needs no edit here.
DriverSection = dataclasses.make_dataclass(
    "DriverSection", [("kind", Literal[DRIVER_KINDS]),
                      *((kind, Optional[driver_config_class(kind)], None) for kind in DRIVER_KINDS)],
    bases=(Section,), frozen=True,
    namespace={"__doc__": "`kind` picks the backend; its own section (driver.<kind>) configures it, "
                          "and may be left out when its defaults will do.",
               "__module__": __name__,
               "__pydantic_config__": {**SETTINGS, "json_schema_extra": _chosen_section_rule()}})


@dataclass(frozen=True)
class TelemetryConfig(Section):
    """Where each run's ticks are written, and the live viewers."""

    path: Optional[Text] = None
    keep: Optional[NonNegativeWhole] = None  # rotated runs kept; None: all
    live: Optional[LiveConfig] = None  # Foxglove and PlotJuggler while it runs (rip_daemon/service/live.py)
    format: Literal["csv", "mcap"] = "csv"   # mcap: the path must end in .mcap


@dataclass(frozen=True)
class ControlConfig(Section):
    """The daemon's control socket (`stop`, `status`, `move`)."""

    socket: Text = DEFAULT_SOCKET


@dataclass(frozen=True, kw_only=True)
class ConfigFile:
    """A rip-daemon config file: the plant, the controller designed for it, the safety limits, the
    driver, and optionally the loop, the reference, the telemetry and the control socket."""

    __pydantic_config__ = {**SETTINGS, "title": "rip-daemon config"}

    plant: FurutaParameters
    loop: LoopConfig = LoopConfig()
    controller: ControllerConfig
    limits: LimitsConfig
    reference: ReferenceConfig = ReferenceConfig()
    driver: DriverSection
    telemetry: TelemetryConfig = TelemetryConfig()
    control: ControlConfig = ControlConfig()
