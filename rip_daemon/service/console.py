"""What `start` tells a person while it runs, said after the tick's write: the supervisor's state
changes and faults (which happen inside its checks, before 0 V is written: a log line there could
block on the journal), an event when each reference change starts, and on a terminal a hint once
a second while it waits to engage. Each event also goes to the live viewers, if any."""

from __future__ import annotations

import math
from typing import Any, Optional

from rip_daemon.safety.faults import Fault, FaultKind, State
from rip_daemon.service.logs import Throttle

HINT_INTERVAL_S = 1.0


class ConsoleEvents:
    """A loop `Service`: logs what the tick saw, once its voltage is written."""

    def __init__(self, log: Any, hints: bool, live: Any = None, driver_kind: str = "") -> None:
        self._log = log
        self._hints = hints
        self._live = live
        self._driver_kind = driver_kind
        self._throttle = Throttle(HINT_INTERVAL_S)
        self._last_change: Optional[tuple[int, int]] = None
        self._pending: list[tuple] = []

    # the supervisor's callbacks: only queue, in the tick
    def on_state_change(self, old: State, new: State, why: str) -> None:
        self._pending.append(("state", old, new, why))

    def on_fault(self, fault: Fault) -> None:
        self._pending.append(("fault", fault))

    def poll(self, loop: Any) -> None:
        for item in self._pending:
            self._say(loop, item)
        self._pending.clear()
        change = loop.reference_segment
        if change is not None and (change[2], change[0]) != self._last_change:
            self._last_change = (change[2], change[0])
            self._log.info("reference", change=change[0], to_rad=change[1], t=loop.t)  # the terminal rounds
            self._to_live(loop.t, "reference", f"reference change {change[0]}: to {change[1]:+.4f} rad")
        if self._hints and loop.supervisor.state is State.WAITING and self._throttle.ready(loop.t):
            self._log.info("waiting", hint=waiting_hint(loop.supervisor, loop.alpha, loop.beta))

    def _say(self, loop: Any, item: tuple) -> None:
        if item[0] == "state":
            _kind, old, new, why = item
            (self._log.warning if new is State.FAULT else self._log.info)("state", old=old, new=new, reason=why)
            self._to_live(loop.t, "state", f"{old} -> {new}: {why}")
            return
        fault = item[1]
        if fault.kind is FaultKind.OUTPUT_UNCONFIRMED:
            self._log.critical("output unconfirmed", t=round(fault.t, 3), reason=fault.reason,
                               driver=self._driver_kind)
        self._to_live(fault.t, "fault", fault.reason)

    def _to_live(self, t: float, kind: str, text: str) -> None:
        if self._live is not None:
            self._live.event(t, kind, text)

    def flush(self, loop: Any) -> None:
        """Say what is still queued (the final tick's stop runs no services)."""
        self.poll(loop)


def waiting_hint(sup: Any, alpha: float, beta: float) -> str:
    """One sentence: where the pendulum is and what engaging needs."""
    lim = sup.limits
    if not math.isfinite(beta):
        return "waiting: no reading yet"
    up = abs(math.remainder(beta, 2.0 * math.pi))
    if up < lim.engage_angle:
        text = (f"waiting: upright (|beta| {up:.2f} rad); balancing engages once it has been held nearly still "
                f"for {lim.engage_hold:g} s")
    else:
        text = (f"waiting: |beta| {up:.2f} rad from upright; balancing engages below {lim.engage_angle:g} rad "
                f"held nearly still for {lim.engage_hold:g} s")
    swing = sup.swing_up
    if swing is not None and sup.swing_allowed:
        from rip_daemon.safety.supervisor import SWING_START_ARM_FRACTION

        down = abs(math.remainder(beta - math.pi, 2.0 * math.pi))
        room = SWING_START_ARM_FRACTION * lim.arm_angle
        text += (f"; or, hanging ({down:.2f} rad from the bottom) within {swing.start_angle:g} rad and still for "
                 f"{lim.engage_hold:g} s with |alpha| {abs(alpha):.2f} rad under {room:g} rad, the swing-up starts")
    return text
