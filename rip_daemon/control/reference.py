"""The reference schedule r(t) = sum of amplitude * step(t - at) (paper Section 4.1)."""

from __future__ import annotations

import bisect
from dataclasses import dataclass, field


@dataclass(frozen=True)
class Step:
    """One step of the schedule: at `at` seconds, r jumps by `amplitude` rad."""

    at: float = field(metadata={"non_negative": True})
    amplitude: float


class StepSchedule:
    """Piecewise-constant r(t); t counts from the moment balancing engaged."""

    def __init__(self, steps: tuple[Step, ...]) -> None:
        self.steps = tuple(sorted(steps, key=lambda s: s.at))
        self._times = [s.at for s in self.steps]
        self._levels = []
        level = 0.0
        for s in self.steps:
            level += s.amplitude
            self._levels.append(level)

    def __call__(self, t: float) -> float:
        i = bisect.bisect_right(self._times, t + 1e-9)  # a tick on a step time sees the step
        return self._levels[i - 1] if i else 0.0

    def level_before(self, index: int) -> float:
        """r just before step `index` fires."""
        return self._levels[index - 1] if index else 0.0

    def level_after(self, index: int) -> float:
        """r just after step `index` fired."""
        return self._levels[index]
