"""The driver interface every backend implements, and the guarantees every driver gives.

Template methods: `read`, `write`, `safe_off` and `close` are final here; drivers implement
the `_open`, `_read`, `_write` and `_close` hooks. The base guarantees, for every driver, that
a write is finite and within the hardware voltage limit, that open ends at 0 V, that `safe_off`
and `close` are idempotent and never raise, and that every failure surfaces as a `hal.errors`
exception. These are device-side guards, not decisions: when the motor may be driven is decided
above the HAL, by the daemon's supervisor. A driver is a context manager: `with driver:` opens
it (at 0 V) and, whatever happens inside, writes 0 V and closes it.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Callable, Protocol, runtime_checkable

from hal.errors import DriverIOError, DriverOpenError, HalError


def clamp_voltage(volts: float, limit: float) -> float:
    """Saturate `volts` to [-limit, +limit]; the single saturation rule of the project."""
    if volts > limit:
        return limit
    if volts < -limit:
        return -limit
    return volts


def wrap_angle(angle: float) -> float:
    """angle wrapped to (-pi, pi]: how every driver reports beta (an angle, not a count of turns)."""
    w = math.remainder(angle, 2.0 * math.pi)
    return math.pi if w <= -math.pi else w


@dataclass(frozen=True)
class DriverContext:
    """What the daemon hands a driver besides its own config section.

    `clock` is the loop's time source in seconds (virtual in lockstep runs), `voltage_limit`
    the hard output limit, `period_s` the loop period (drivers size their I/O deadlines on it).
    Anything only one backend needs is in that backend's own config section.
    """

    clock: Callable[[], float]
    voltage_limit: float
    period_s: float


@runtime_checkable
class TruthSource(Protocol):
    """An optional capability: a driver that knows the plant's true state (the simulated one)."""

    def ground_truth(self) -> tuple[float, float, float, float]:
        """(alpha, beta, alpha_dot, beta_dot) as they really are, unquantised."""
        ...


class Driver(ABC):
    """One rotary-pendulum rig: two angle sensors (rad) and one motor voltage (V)."""

    kind: str = "abstract"

    def __init__(self, context: DriverContext) -> None:
        self._context = context
        self._is_open = False
        self._last_written = 0.0

    # ----- lifecycle -------------------------------------------------------------------
    def open(self) -> None:
        """Open the device and leave it at 0 V. Raises DriverOpenError with a clear sentence."""
        if self._is_open:
            return
        self._open()
        self._is_open = True
        try:
            self.write(0.0)
        except BaseException as exc:  # whatever went wrong, nothing is left open
            self._is_open = False
            try:
                self._close()
            except Exception:  # noqa: BLE001 - the first failure is the one to report
                pass
            if isinstance(exc, HalError):
                raise DriverOpenError(f"{self.kind} driver: the device did not accept 0 V at open ({exc})") from None
            raise

    def __enter__(self) -> "Driver":
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Drive 0 V (best effort) and release the device. Idempotent, never raises."""
        if not self._is_open:
            return
        self.safe_off()
        try:
            self._close()
        except Exception:  # noqa: BLE001 - closing must never raise, whatever the driver does
            pass
        finally:
            self._is_open = False

    def safe_off(self) -> bool:
        """Try to write 0 V; True when the device confirmed it. Never raises."""
        if not self._is_open:
            return False
        try:
            applied = self._write(0.0)
        except Exception:  # noqa: BLE001 - a safety path must never raise, whatever the driver does
            return False
        if applied != 0.0:
            return False
        self._last_written = 0.0
        return True

    def safe_off_minimal(self) -> bool:
        """The shortest path to 0 V for a driver that is not open (`rip-daemon safe-off`,
        systemd's ExecStopPost after a crash): open only what drives the motor, write 0 V,
        release it. True when the device confirmed 0 V; DriverOpenError when the output itself
        cannot be reached. Never touches the encoders, so a broken sensor cannot stop it."""
        if self._is_open:
            return self.safe_off()
        return self._safe_off_minimal()

    def _safe_off_minimal(self) -> bool:
        """Backends with a shorter path override this; the default is open, 0 V, close."""
        with self:
            return self.safe_off()

    @property
    def protections(self) -> tuple[str, ...]:
        """What stops the motor on the device side if this host dies, as armed now (for status)."""
        return ()

    # ----- per tick --------------------------------------------------------------------
    def read(self) -> tuple[float, float]:
        """Return (alpha, beta) in rad: arm angle, pendulum angle from upright."""
        if not self._is_open:
            raise DriverIOError(f"{self.kind} driver: read while not open")
        return self._read()

    def write(self, volts: float) -> float:
        """Write a motor voltage, saturated at the hard limit; returns the voltage the device
        really applies (after its own clipping: an AO range, a supply below the limit), or raises."""
        if not self._is_open:
            raise DriverIOError(f"{self.kind} driver: write while not open")
        if not math.isfinite(volts):
            raise DriverIOError(f"{self.kind} driver: refusing non-finite voltage {volts!r}")
        applied = self._write(clamp_voltage(volts, self._context.voltage_limit))
        if applied == applied:  # NaN: the device confirmed nothing, the last confirmed value stands
            self._last_written = applied
        return applied

    @property
    def is_open(self) -> bool:
        return self._is_open

    @property
    def last_written(self) -> float:
        """The last voltage the device confirmed it applies (0 after a confirmed safe_off)."""
        return self._last_written

    # ----- hooks -----------------------------------------------------------------------
    @abstractmethod
    def _open(self) -> None: ...

    @abstractmethod
    def _read(self) -> tuple[float, float]: ...

    @abstractmethod
    def _write(self, volts: float) -> float:
        """Apply `volts` (finite, within the limit); return what the motor really gets, or raise."""

    @abstractmethod
    def _close(self) -> None: ...
