"""How long a condition has held without a break: the supervisor's "held nearly still for
engage_hold" (upright for balancing by hand, hanging for a swing-up)."""

from __future__ import annotations

from typing import Optional


class HoldTimer:
    """How long a condition has held without a break, tick by tick."""

    def __init__(self) -> None:
        self.since: Optional[float] = None

    def held(self, t: float, ok: bool, needed: float) -> bool:
        """Report this tick's condition; True once it has held for `needed` seconds."""
        if not ok:
            self.since = None
            return False
        if self.since is None:
            self.since = t
        return t - self.since >= needed - 1e-9
