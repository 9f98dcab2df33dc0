"""Bounded-memory histograms for latency and compute time (microseconds)."""

from __future__ import annotations

import math

_LINEAR_US = 1024          # 1-us buckets below this
_PER_OCTAVE = 64           # then 64 buckets per doubling (about 1.1 % wide)
_OCTAVES = 24              # up to about 1024 us * 2^24 = 4.7 hours


class Histogram:
    """Counts of values in fixed log-linear buckets: constant memory however long the run."""

    def __init__(self) -> None:
        self._counts = [0] * (_LINEAR_US + _PER_OCTAVE * _OCTAVES + 1)
        self.count = 0
        self.max = 0.0
        self.total = 0.0

    def add(self, value_us: float) -> None:
        v = value_us if value_us > 0.0 else 0.0
        if v < _LINEAR_US:
            i = int(v)
        else:
            i = _LINEAR_US + int(_PER_OCTAVE * math.log2(v / _LINEAR_US))
            if i >= len(self._counts):
                i = len(self._counts) - 1
        self._counts[i] += 1
        self.count += 1
        self.total += v
        if v > self.max:
            self.max = v

    def percentile(self, q: float) -> float:
        """The lower edge of the bucket holding the q-th percentile (0 when empty)."""
        if self.count == 0:
            return 0.0
        rank = max(1, math.ceil(q / 100.0 * self.count))
        seen = 0
        for i, c in enumerate(self._counts):
            seen += c
            if seen >= rank:
                return min(float(_bucket_floor(i)), self.max)
        return self.max

    def summary(self) -> dict[str, float]:
        return {"p50": self.percentile(50), "p99": self.percentile(99), "max": self.max,
                "mean": self.total / self.count if self.count else 0.0, "count": self.count}


def _bucket_floor(i: int) -> float:
    if i < _LINEAR_US:
        return float(i)
    return _LINEAR_US * 2.0 ** ((i - _LINEAR_US) / _PER_OCTAVE)
