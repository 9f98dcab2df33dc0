"""The notify protocol against real AF_UNIX datagram sockets standing in for $NOTIFY_SOCKET.

Pacing is driven by an injected clock, never by sleeping: every expectation is exact.
"""

from __future__ import annotations

import os
import shutil
import socket
import tempfile
import uuid
from pathlib import Path
from types import SimpleNamespace
from typing import Iterator

import pytest
from structlog.testing import capture_logs

from rip_daemon.service.sd_notify import Notifier, status_line, watchdog_usec_from
from rip_daemon.run.stats import Histogram


class FakeTime:
    """An injected monotonic clock that moves only when told to."""

    def __init__(self) -> None:
        self.t = 500.0

    def __call__(self) -> float:
        return self.t


class Manager:
    """The service manager's end: a bound datagram socket we read without blocking."""

    def __init__(self, bind_to: str) -> None:
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(bind_to)
        self.sock.setblocking(False)

    def messages(self) -> list[str]:
        out = []
        while True:
            try:
                out.append(self.sock.recv(4096).decode())
            except BlockingIOError:
                return out

    def close(self) -> None:
        self.sock.close()


def fake_loop(**kw: object) -> SimpleNamespace:
    """The attributes of ControlLoop the notifier reads (latency is a real Histogram)."""
    latency = Histogram()
    for us in (20.0, 30.0, 40.0, 2500.0):
        latency.add(us)
    loop = SimpleNamespace(ticks=0, overruns=0, consecutive_late=0, latency=latency,
                           compute=Histogram(), t=0.0, r=0.0, alpha=0.0, beta=0.0, u=0.0,
                           supervisor=SimpleNamespace(state="waiting_upright", fault_reason=None,
                                                      latched=False),
                           period_s=0.005, request_stop=lambda reason: None)
    for key, value in kw.items():
        setattr(loop, key, value)
    return loop


def tick(loop: SimpleNamespace, clock: FakeTime, notifier: Notifier, late: bool = False) -> None:
    """One loop tick as the loop does it: counters updated, then the service polled."""
    loop.ticks += 1
    loop.t += loop.period_s
    loop.consecutive_late = loop.consecutive_late + 1 if late else 0
    clock.t += loop.period_s
    notifier.poll(loop)


@pytest.fixture
def short_dir(tmp_path: Path) -> Iterator[Path]:
    """A directory short enough for AF_UNIX paths, inside tmp_path when possible."""
    if len(str(tmp_path)) < 80:
        yield tmp_path
        return
    d = Path(tempfile.mkdtemp(prefix="rip-", dir="/tmp"))
    try:
        yield d
    finally:
        shutil.rmtree(d, ignore_errors=True)


@pytest.fixture
def manager(short_dir: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[Manager]:
    """A file-system notify socket, named in the environment as systemd would."""
    path = str(short_dir / "notify")
    m = Manager(path)
    monkeypatch.setenv("NOTIFY_SOCKET", path)
    monkeypatch.setenv("WATCHDOG_USEC", "2000000")
    monkeypatch.setenv("WATCHDOG_PID", str(os.getpid()))
    yield m
    m.close()


@pytest.fixture
def clock() -> FakeTime:
    return FakeTime()


# ----- environment ---------------------------------------------------------------------
def test_from_environment_path_socket(manager: Manager, clock: FakeTime) -> None:
    n = Notifier.from_environment(now=clock)
    assert n.enabled and n.watchdog_usec == 2_000_000
    assert n.ready("waiting for the pendulum")
    assert manager.messages() == ["READY=1\nSTATUS=waiting for the pendulum"]
    n.close()


def test_from_environment_abstract_socket(monkeypatch: pytest.MonkeyPatch, clock: FakeTime) -> None:
    name = f"rip-daemon-test-{uuid.uuid4().hex}"
    m = Manager("\0" + name)
    try:
        monkeypatch.setenv("NOTIFY_SOCKET", "@" + name)
        monkeypatch.delenv("WATCHDOG_USEC", raising=False)
        n = Notifier.from_environment(now=clock)
        assert n.enabled and n.watchdog_usec == 0
        n.ready()
        n.status("ok")
        n.stopping()
        assert m.messages() == ["READY=1", "STATUS=ok", "STOPPING=1"]
    finally:
        m.close()


def test_without_notify_socket_everything_is_a_no_op(monkeypatch: pytest.MonkeyPatch,
                                                      clock: FakeTime) -> None:
    monkeypatch.delenv("NOTIFY_SOCKET", raising=False)
    monkeypatch.setenv("WATCHDOG_USEC", "2000000")
    n = Notifier.from_environment(now=clock)
    assert not n.enabled
    assert n.send("READY=1") is False
    loop = fake_loop()
    tick(loop, clock, n)   # must not raise


def test_explicit_environment_mapping(manager: Manager) -> None:
    n = Notifier.from_environment({"NOTIFY_SOCKET": manager.sock.getsockname(),
                                   "WATCHDOG_USEC": "500000"}, pid=1234)
    assert n.enabled and n.watchdog_usec == 500_000


@pytest.mark.parametrize("env, usec", [
    ({"WATCHDOG_USEC": "2000000"}, 2_000_000),
    ({"WATCHDOG_USEC": "2000000", "WATCHDOG_PID": "42"}, 2_000_000),
    ({"WATCHDOG_USEC": "2000000", "WATCHDOG_PID": "43"}, 0),     # meant for another process
    ({"WATCHDOG_USEC": "2000000", "WATCHDOG_PID": "x"}, 0),
    ({"WATCHDOG_USEC": "soon"}, 0),
    ({"WATCHDOG_USEC": "0"}, 0),
    ({"WATCHDOG_USEC": "-5"}, 0),
    ({}, 0),
])
def test_watchdog_usec_from(env: dict, usec: int) -> None:
    assert watchdog_usec_from(env, pid=42) == usec


def test_watchdog_for_another_pid_is_never_pinged(manager: Manager, clock: FakeTime,
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("WATCHDOG_PID", str(os.getpid() + 1))
    n = Notifier.from_environment(now=clock)
    loop = fake_loop()
    msgs: list[str] = []
    for _ in range(1100):    # 5.5 s: clear of the 1 s boundaries
        tick(loop, clock, n)
        msgs += manager.messages()
    assert "WATCHDOG=1" not in msgs and sum("STATUS=" in m for m in msgs) == 6


# ----- the loop service ----------------------------------------------------------------
def test_first_tick_sends_ready_then_watchdog(manager: Manager, clock: FakeTime) -> None:
    n = Notifier.from_environment(now=clock)
    loop = fake_loop()
    n.poll(loop)                       # before any tick: no reading yet, nothing to report
    assert manager.messages() == []
    tick(loop, clock, n)
    msgs = manager.messages()
    assert msgs[0].startswith("READY=1\nSTATUS=waiting_upright, t=0.0 s, overruns=0")
    assert msgs[1:] == ["WATCHDOG=1"]
    for _ in range(100):
        tick(loop, clock, n)
    assert "READY=1" not in "".join(manager.messages())   # once only


def test_ready_sent_by_hand_is_not_repeated(manager: Manager, clock: FakeTime) -> None:
    n = Notifier.from_environment(now=clock)
    assert n.ready() is True
    assert n.ready() is False
    tick(fake_loop(), clock, n)
    msgs = manager.messages()
    assert msgs[:2] == ["READY=1", "WATCHDOG=1"]
    assert len(msgs) == 3 and msgs[2].startswith("STATUS=waiting_upright")


def test_ready_on_first_tick_can_be_turned_off(manager: Manager, clock: FakeTime) -> None:
    n = Notifier.from_environment(now=clock, ready_on_first_tick=False)
    tick(fake_loop(), clock, n)
    msgs = manager.messages()
    assert not any(m.startswith("READY=1") for m in msgs)
    assert msgs[0] == "WATCHDOG=1"


def test_pacing_at_200_hz_for_ten_seconds(manager: Manager, clock: FakeTime) -> None:
    """WATCHDOG_USEC = 2 s: a ping each second; STATUS each second; READY once (10.5 s run)."""
    n = Notifier.from_environment(now=clock)
    loop = fake_loop()
    msgs: list[str] = []
    for _ in range(2100):
        tick(loop, clock, n)
        msgs += manager.messages()    # systemd reads as they come (its queue holds ~10)
    assert n.dropped == 0
    assert sum(m == "WATCHDOG=1" for m in msgs) == 11          # at 0, 1, ..., 10 s
    assert sum(m.startswith("STATUS=") for m in msgs) == 10    # plus the one sent with READY
    assert sum(m.startswith("READY=1") for m in msgs) == 1
    assert n.sent == len(msgs)


def test_watchdog_only_while_ticks_are_on_time(manager: Manager, clock: FakeTime) -> None:
    n = Notifier.from_environment(now=clock)
    loop = fake_loop()
    tick(loop, clock, n)
    manager.messages()
    # The loop falls behind: every tick late for 2.5 s. No ping, although two are due.
    msgs: list[str] = []
    for _ in range(500):
        tick(loop, clock, n, late=True)
        msgs += manager.messages()
    assert "WATCHDOG=1" not in msgs
    assert sum(m.startswith("STATUS=") for m in msgs) == 2   # STATUS keeps going
    # One tick on time again: the overdue ping goes out at once, then the normal pace.
    tick(loop, clock, n)
    assert manager.messages() == ["WATCHDOG=1"]


def test_no_ping_without_a_new_tick(manager: Manager, clock: FakeTime) -> None:
    n = Notifier.from_environment(now=clock)
    loop = fake_loop()
    tick(loop, clock, n)
    manager.messages()
    clock.t += 5.0
    n.poll(loop)          # polled again, but the loop has not ticked since the last ping
    assert [m for m in manager.messages() if m == "WATCHDOG=1"] == []
    tick(loop, clock, n)
    assert "WATCHDOG=1" in manager.messages()


def test_without_watchdog_usec_no_pings(manager: Manager, clock: FakeTime,
                                         monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("WATCHDOG_USEC")
    n = Notifier.from_environment(now=clock)
    loop = fake_loop()
    msgs: list[str] = []
    for _ in range(1100):    # 5.5 s: clear of the 1 s boundaries
        tick(loop, clock, n)
        msgs += manager.messages()
    assert "WATCHDOG=1" not in msgs and sum("STATUS=" in m for m in msgs) == 6


def test_status_line_contents(manager: Manager, clock: FakeTime) -> None:
    loop = fake_loop(t=12.345, overruns=7)
    loop.supervisor.state = "balancing"
    p99 = loop.latency.percentile(99)
    assert status_line(loop) == f"balancing, t=12.3 s, overruns=7, p99 latency={p99:.0f} us"
    loop.supervisor.state, loop.supervisor.latched = "fault", True
    loop.supervisor.fault_reason = "arm limit:\n|alpha| = 2.1 rad"
    n = Notifier.from_environment(now=clock)
    n.status(status_line(loop))
    (msg,) = manager.messages()
    assert "\n" not in msg
    assert msg.startswith("STATUS=fault, t=12.3 s, overruns=7, p99 latency=")
    assert msg.endswith("; latched fault: arm limit: |alpha| = 2.1 rad")


def test_status_is_bounded(manager: Manager, clock: FakeTime) -> None:
    n = Notifier.from_environment(now=clock)
    n.status("x" * 10_000)
    (msg,) = manager.messages()
    assert len(msg) <= len("STATUS=") + 200


def test_stopping_is_sent_once(manager: Manager, clock: FakeTime) -> None:
    n = Notifier.from_environment(now=clock)
    assert n.stopping("stop requested over the control socket")
    assert not n.stopping()
    assert manager.messages() == ["STOPPING=1\nSTATUS=stop requested over the control socket"]


# ----- failures never reach the loop ---------------------------------------------------
def test_dead_socket_logs_once_and_disables(short_dir: Path, clock: FakeTime,
                                            monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("NOTIFY_SOCKET", str(short_dir / "gone"))
    monkeypatch.setenv("WATCHDOG_USEC", "2000000")
    n = Notifier.from_environment(now=clock)
    loop = fake_loop()
    with capture_logs() as logs:
        for _ in range(500):
            tick(loop, clock, n)
        assert n.send("STATUS=still nothing") is False
    assert not n.enabled
    assert len(logs) == 1 and logs[0]["event"] == "sd_notify disabled: send failed"


def test_manager_that_went_away_disables(manager: Manager, clock: FakeTime) -> None:
    n = Notifier.from_environment(now=clock)
    assert n.ready()
    manager.close()
    os.unlink(os.environ["NOTIFY_SOCKET"])
    with capture_logs() as logs:
        assert n.watchdog() is False
        assert n.watchdog() is False
    assert not n.enabled and len(logs) == 1


def test_full_queue_drops_messages_but_stays_enabled(manager: Manager, clock: FakeTime) -> None:
    n = Notifier.from_environment(now=clock)
    with capture_logs() as logs:
        for _ in range(100_000):
            if not n.send("WATCHDOG=1"):
                break
    assert n.dropped == 1 and n.enabled
    assert len(logs) == 1 and "busy" in logs[0]["event"]
    manager.messages()              # the manager catches up
    assert n.send("WATCHDOG=1") is True


def test_unsupported_address_is_disabled(monkeypatch: pytest.MonkeyPatch, clock: FakeTime) -> None:
    monkeypatch.setenv("NOTIFY_SOCKET", "vsock:2:1234")
    with capture_logs() as logs:
        n = Notifier.from_environment(now=clock)
    assert not n.enabled and len(logs) == 1
    tick(fake_loop(), clock, n)
