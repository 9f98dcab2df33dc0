"""What `start` tells a person while it runs: an event when each reference change starts (in the
journal too), and on a terminal a hint once a second while it waits to engage, saying what it is
waiting for."""

from __future__ import annotations

import math
from typing import Any, Optional

from rip_daemon.safety.faults import State
from rip_daemon.service.logs import Throttle

HINT_INTERVAL_S = 1.0


class ConsoleEvents:
    """A loop `Service`: logs reference changes, and (`hints`) why it is still waiting."""

    def __init__(self, log: Any, hints: bool) -> None:
        self._log = log
        self._hints = hints
        self._throttle = Throttle(HINT_INTERVAL_S)
        self._last_segment: Optional[tuple[int, float]] = None

    def poll(self, loop: Any) -> None:
        segment = loop.reference_segment
        if segment != self._last_segment:
            if segment is not None:
                self._log.info("reference", change=segment[0] + 1, to_rad=round(segment[1], 4), t=round(loop.t, 3))
            self._last_segment = segment
        if self._hints and loop.supervisor.state is State.WAITING and self._throttle.ready(loop.t):
            self._log.info("waiting", hint=waiting_hint(loop.supervisor, loop.beta))


def waiting_hint(sup: Any, beta: float) -> str:
    """One sentence: where the pendulum is and what engaging needs."""
    lim = sup.limits
    if not math.isfinite(beta):
        return "waiting: no reading yet"
    up = abs(math.remainder(beta, 2.0 * math.pi))
    text = (f"waiting: |beta| {up:.2f} rad from upright; balancing engages below {lim.engage_angle:g} rad "
            f"held nearly still for {lim.engage_hold:g} s")
    swing = getattr(sup, "swing_up", None)
    if swing is not None and sup.swing_allowed:
        down = abs(math.remainder(beta - math.pi, 2.0 * math.pi))
        text += (f"; or hanging ({down:.2f} rad from the bottom) within {swing.start_angle:g} rad, still for "
                 f"{lim.engage_hold:g} s, the swing-up starts")
    return text
