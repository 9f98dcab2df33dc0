"""Clocks the loop is paced by: the wall clock (CLOCK_MONOTONIC) or a virtual one (lockstep)."""

from __future__ import annotations

import time
from typing import Protocol


class Clock(Protocol):
    """Seconds on a monotonic time line, and a way to wait until an absolute time on it."""

    def now(self) -> float: ...

    def sleep_until(self, deadline: float) -> None: ...


class MonotonicClock:
    """The wall clock. time.sleep in Python 3.11 sleeps to an absolute CLOCK_MONOTONIC deadline."""

    def now(self) -> float:
        return time.monotonic()

    def sleep_until(self, deadline: float) -> None:
        delay = deadline - time.monotonic()
        if delay > 0.0:
            time.sleep(delay)


class VirtualClock:
    """Time that only moves when the loop waits: every tick starts exactly on its deadline."""

    def __init__(self, start: float = 0.0) -> None:
        self._t = start

    def now(self) -> float:
        return self._t

    def sleep_until(self, deadline: float) -> None:
        if deadline > self._t:
            self._t = deadline

    def advance(self, seconds: float) -> None:
        """Let time pass as if the loop had been stalled (for overrun tests)."""
        self._t += seconds
