"""The systemd notify protocol (sd_notify(3)), spoken by the daemon itself without libsystemd.

systemd passes the address of its notification socket in $NOTIFY_SOCKET (a file system path,
or an abstract-namespace name written with a leading '@') and, when the unit sets WatchdogSec=,
the watchdog interval in $WATCHDOG_USEC (for the process named in $WATCHDOG_PID, when that is
set). A message is one datagram of newline-separated KEY=VALUE assignments.

The Notifier is a loop service: `poll(loop)` runs once per tick after the motor write and does
almost nothing in the common case (one clock read and two comparisons). It

* sends READY=1 after the first tick (the driver is open and the first reading has arrived),
  unless `ready()` was called earlier;
* sends WATCHDOG=1 every half watchdog interval, but only while the loop is healthy: it has
  ticked since the previous ping and the last tick was on time (loop.consecutive_late == 0).
  A stalled or persistently late loop stops pinging, systemd aborts the service after
  WatchdogSec, and ExecStopPost= (`rip-daemon safe-off`) drives the motor to 0 V;
* sends STATUS=<state, t, overruns, p99 latency> about once a second.

Nothing here raises into the loop: a send that fails is logged once and the notifier disables
itself (a full socket queue only drops that one message).
"""

from __future__ import annotations

import os
import socket
import time
from typing import Callable, Mapping, Optional, Protocol

import structlog

from rip_daemon.safety.faults import State

STATUS_INTERVAL_S = 1.0
MAX_STATUS_CHARS = 200

_log = structlog.get_logger(__name__)


class _Supervisor(Protocol):
    state: str
    fault_reason: Optional[str]
    latched: bool


class _Histogram(Protocol):
    def percentile(self, q: float) -> float: ...


class LoopView(Protocol):
    """What the notifier reads from the control loop."""

    ticks: int
    overruns: int
    consecutive_late: int
    t: float
    latency: _Histogram
    supervisor: _Supervisor


class Notifier:
    """A client of the service manager's notification socket; a no-op when there is none."""

    def __init__(self, address: Optional[str], *, watchdog_usec: int = 0,
                 now: Callable[[], float] = time.monotonic,
                 status_interval_s: float = STATUS_INTERVAL_S,
                 ready_on_first_tick: bool = True) -> None:
        self.address = address
        self._now = now
        self._status_interval = status_interval_s
        self._auto_ready = ready_on_first_tick
        self._watchdog_period: Optional[float] = watchdog_usec / 2e6 if watchdog_usec > 0 else None
        self._watchdog_usec = watchdog_usec if watchdog_usec > 0 else 0
        self._sock: Optional[socket.socket] = None
        self._target: Optional[str] = None
        self._ready_sent = False
        self._stopping_sent = False
        self._busy_logged = False
        self._next_watchdog = float("-inf")
        self._next_status = float("-inf")
        self._ticks_at_ping = 0
        self.sent = 0
        self.dropped = 0
        if address:
            self._open(address)

    @classmethod
    def from_environment(cls, environ: Optional[Mapping[str, str]] = None, *,
                         pid: Optional[int] = None, now: Callable[[], float] = time.monotonic,
                         status_interval_s: float = STATUS_INTERVAL_S,
                         ready_on_first_tick: bool = True) -> "Notifier":
        """The notifier systemd asked for via $NOTIFY_SOCKET, $WATCHDOG_USEC and $WATCHDOG_PID."""
        env = os.environ if environ is None else environ
        address = env.get("NOTIFY_SOCKET") or None
        usec = watchdog_usec_from(env, os.getpid() if pid is None else pid)
        return cls(address, watchdog_usec=usec, now=now, status_interval_s=status_interval_s,
                   ready_on_first_tick=ready_on_first_tick)

    def _open(self, address: str) -> None:
        """Create the datagram socket; an address we cannot use disables the notifier."""
        if address.startswith("@"):
            target = "\0" + address[1:]        # Linux abstract namespace
        elif address.startswith("/"):
            target = address
        else:
            _log.warning("sd_notify disabled: unsupported NOTIFY_SOCKET address", address=address)
            return
        try:
            sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
            sock.setblocking(False)
        except OSError as exc:
            _log.warning("sd_notify disabled: cannot create a socket", error=str(exc))
            return
        self._sock, self._target = sock, target

    # ----- state -------------------------------------------------------------------------
    @property
    def enabled(self) -> bool:
        """Whether messages are being sent (a notification socket is set and still works)."""
        return self._sock is not None

    @property
    def watchdog_usec(self) -> int:
        """The watchdog interval systemd set for this process, 0 when there is none."""
        return self._watchdog_usec

    # ----- messages ----------------------------------------------------------------------
    def send(self, message: str) -> bool:
        """Send one notification datagram; False if it was not sent. Never raises."""
        sock = self._sock
        if sock is None or self._target is None:
            return False
        try:
            sock.sendto(message.encode("utf-8", "replace"), self._target)
        except BlockingIOError:
            self._note_busy()
            return False
        except OSError as exc:
            self._disable(exc)
            return False
        self.sent += 1
        return True

    def ready(self, status: Optional[str] = None) -> bool:
        """READY=1 (with an optional STATUS=): start-up is complete. Sent once."""
        if self._ready_sent:
            return False
        self._ready_sent = True
        return self.send(_with_status("READY=1", status))

    def stopping(self, status: Optional[str] = None) -> bool:
        """STOPPING=1 (with an optional STATUS=): the daemon is shutting down. Sent once."""
        if self._stopping_sent:
            return False
        self._stopping_sent = True
        return self.send(_with_status("STOPPING=1", status))

    def status(self, text: str) -> bool:
        """STATUS=<text>, shown by `systemctl status` (made one line and bounded)."""
        return self.send(_with_status(None, text))

    def watchdog(self) -> bool:
        """WATCHDOG=1: the keep-alive ping."""
        return self.send("WATCHDOG=1")

    def close(self) -> None:
        """Close the socket; later sends are no-ops."""
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    # ----- per tick ------------------------------------------------------------------------
    def poll(self, loop: LoopView) -> None:
        """Once per tick: READY after the first tick, WATCHDOG while healthy, STATUS each second."""
        if self._sock is None or loop.ticks == 0:
            return  # nothing to report before the first reading
        now = self._now()
        if not self._ready_sent and self._auto_ready:
            self.ready(status_line(loop))
            self._next_status = now + self._status_interval
        if self._watchdog_period is not None and now >= self._next_watchdog and self.healthy(loop):
            self.watchdog()
            self._ticks_at_ping = loop.ticks
            self._next_watchdog = now + self._watchdog_period
        if now >= self._next_status:
            self.status(status_line(loop))
            self._next_status = now + self._status_interval

    def healthy(self, loop: LoopView) -> bool:
        """The loop has ticked since the previous ping and its last tick was not late."""
        return loop.ticks > self._ticks_at_ping and loop.consecutive_late == 0

    # ----- failures ------------------------------------------------------------------------
    def _note_busy(self) -> None:
        """The manager's queue is full: this message is lost, later ones may pass."""
        self.dropped += 1
        if not self._busy_logged:
            self._busy_logged = True
            _log.warning("sd_notify: notification socket busy, message dropped", address=self.address)

    def _disable(self, exc: OSError) -> None:
        """Log once and stop sending: the manager is gone or the socket is unusable."""
        _log.warning("sd_notify disabled: send failed", address=self.address,
                     error=exc.strerror or str(exc))
        self.close()


def watchdog_usec_from(environ: Mapping[str, str], pid: int) -> int:
    """$WATCHDOG_USEC if it is meant for `pid` ($WATCHDOG_PID unset or equal), else 0."""
    owner = environ.get("WATCHDOG_PID")
    if owner:
        try:
            if int(owner) != pid:
                return 0
        except ValueError:
            return 0
    try:
        usec = int(environ.get("WATCHDOG_USEC", "0"))
    except ValueError:
        return 0
    return usec if usec > 0 else 0


def status_line(loop: LoopView) -> str:
    """One line for STATUS=: state, loop time, overruns, p99 latency, then any fault reason."""
    sup = loop.supervisor
    line = (f"{sup.state}, t={loop.t:.1f} s, overruns={loop.overruns}, "
            f"p99 latency={loop.latency.percentile(99):.0f} us")
    if sup.fault_reason and (sup.state == State.FAULT or sup.latched):
        line += f"; {'latched ' if sup.latched else ''}fault: {sup.fault_reason}"
    return line


def _with_status(head: Optional[str], status: Optional[str]) -> str:
    """`head` plus a STATUS= line, the status made one bounded line."""
    lines = [head] if head else []
    if status is not None:
        one_line = " ".join(status.split())[:MAX_STATUS_CHARS]
        lines.append(f"STATUS={one_line}")
    return "\n".join(lines)
