"""The supervisor's vocabulary: the states of a run and the kinds of fault, each with its policy.

A state's value is the text that status, telemetry and the logs carry. A fault kind carries the
words every reason starts with, whether it latches (0 V until `stop`) and the exit code `start`
ends with when it is the latched fault. Nothing decides anything from the text of a reason.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum, StrEnum, unique

from rip_daemon.errors import EXIT_DRIVER, EXIT_FAULT


class State(StrEnum):
    """The state of a run; only `BALANCING` and `SWINGING_UP` may drive the motor."""

    WAITING = "waiting_upright"
    BALANCING = "balancing"
    FAULT = "fault"
    STOPPED = "stopped"
    SWINGING_UP = "swinging_up"  # pumping the pendulum up (controller.swing_up)


@unique  # two kinds with the same policy tuple would otherwise silently be one
class FaultKind(Enum):
    """A kind of fault: (reason prefix, latches, exit code when latched)."""

    FALL = ("fall", False, EXIT_FAULT)
    ARM_LIMIT = ("arm limit", True, EXIT_FAULT)
    IMPLAUSIBLE_READING = ("implausible reading", True, EXIT_FAULT)
    FROZEN_ENCODER = ("frozen encoder", True, EXIT_FAULT)
    OVERRUN = ("overrun", True, EXIT_FAULT)
    NON_FINITE_OUTPUT = ("non-finite output", True, EXIT_FAULT)
    SWING_UP_ATTEMPTS = ("swing-up attempts", True, EXIT_FAULT)  # pumping again and again: stop thrashing
    DRIVER_ERROR = ("driver error", True, EXIT_DRIVER)
    # The device did not confirm 0 V: the motor may still be energised. It supersedes any
    # latched fault, because it is what a person at the rig must know first.
    OUTPUT_UNCONFIRMED = ("output unconfirmed", True, EXIT_DRIVER)

    def __init__(self, label: str, latches: bool, exit_code: int) -> None:
        self.label = label
        self.latches = latches
        self.exit_code = exit_code

    @property
    def key(self) -> str:
        """The kind as machines read it (status and simulate JSON `fault_kind`), e.g. `output_unconfirmed`."""
        return self.name.lower()


@dataclass(frozen=True)
class Fault:
    """One fault as it happened: its kind, when (loop time, s), and what exactly was seen."""

    kind: FaultKind
    t: float
    detail: str

    @property
    def reason(self) -> str:
        """The sentence status, telemetry and the logs show, e.g. `fall: |beta| = 0.61 rad > ...`."""
        return f"{self.kind.label}: {self.detail}"
