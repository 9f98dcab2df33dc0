"""The control socket against a real UNIX socket, driven by poll() from the test thread."""

from __future__ import annotations

import concurrent.futures
import json
import math
import os
import shutil
import socket
import stat
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace
from typing import Callable, Iterator, Optional

import pytest

from rip_daemon.service.control_socket import (
    STOP_REASON,
    AlreadyRunningError,
    ClientError,
    ControlServer,
    NotRunningError,
    ServerLimits,
    SocketPathError,
    request,
)
from rip_daemon.run.stats import Histogram

MAX_POLLS = 2000  # a safety cap for loops that wait on the server; never a timing assertion


# ----- fixtures and helpers ----------------------------------------------------------------
def fake_loop() -> SimpleNamespace:
    """The attributes of ControlLoop the services may read."""
    return SimpleNamespace(ticks=1, overruns=0, consecutive_late=0, latency=Histogram(),
                           compute=Histogram(), t=0.0, r=0.0, alpha=math.nan, beta=0.0, u=0.0,
                           supervisor=SimpleNamespace(state="waiting_upright", fault_reason=None,
                                                      latched=False),
                           period_s=0.005, request_stop=lambda reason: None)


class FakeTime:
    """An injected monotonic clock that moves only when told to."""

    def __init__(self) -> None:
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t


@pytest.fixture
def sock_dir(tmp_path: Path) -> Iterator[Path]:
    """A directory short enough for AF_UNIX paths (108 bytes), inside tmp_path when possible."""
    if len(str(tmp_path)) < 80:
        yield tmp_path
        return
    short = Path(tempfile.mkdtemp(prefix="rip-", dir="/tmp"))
    try:
        yield short
    finally:
        shutil.rmtree(short, ignore_errors=True)


@pytest.fixture
def path(sock_dir: Path) -> str:
    return str(sock_dir / "run" / "control.sock")


class Harness:
    """A ControlServer, the status it serves, the stop requests it made, and a fake loop."""

    def __init__(self, path: str, limits: ServerLimits = ServerLimits(),
                 status: Optional[Callable[[], dict]] = None) -> None:
        self.stops: list[str] = []
        self.now = FakeTime()
        self.loop = fake_loop()
        self.server = ControlServer(path, status or self.status, self.stops.append, limits=limits,
                                    now=self.now)
        self.path = path

    def status(self) -> dict:
        return {"state": "balancing", "t": 1.5, "alpha": math.nan, "beta": 0.01,
                "timing": {"ticks": 300, "latency_us_p99": math.inf}}

    def poll(self, n: int = 1) -> None:
        for _ in range(n):
            self.server.poll(self.loop)

    def run_request(self, command: dict, timeout_s: float = 5.0) -> dict:
        """request() in a worker thread while this thread polls the server, as the loop would."""
        with concurrent.futures.ThreadPoolExecutor(1) as pool:
            future = pool.submit(request, self.path, command, timeout_s)
            for _ in range(20 * MAX_POLLS):
                if future.done():
                    break
                self.poll()
                time.sleep(0.0002)
            return future.result(timeout=timeout_s)


@pytest.fixture
def harness(path: str) -> Iterator[Harness]:
    h = Harness(path)
    h.server.open()
    yield h
    h.server.close()


class Conn:
    """A raw client connection, read without blocking while the server is polled."""

    def __init__(self, h: Harness) -> None:
        self.h = h
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self.sock.connect(h.path)
        self.sock.setblocking(False)
        self.buf = b""
        self.eof = False

    def send(self, data: bytes) -> None:
        self.sock.setblocking(True)
        self.sock.sendall(data)
        self.sock.setblocking(False)

    def _read(self) -> None:
        try:
            while True:
                chunk = self.sock.recv(65536)
                if not chunk:
                    self.eof = True
                    return
                self.buf += chunk
        except BlockingIOError:
            pass
        except ConnectionResetError:
            self.eof = True

    def replies(self, n: int) -> list[dict]:
        """Poll until n reply lines arrived (or the connection ended); return them parsed."""
        for _ in range(MAX_POLLS):
            self._read()
            if self.buf.count(b"\n") >= n or self.eof:
                break
            self.h.poll()
        lines = self.buf.split(b"\n")
        self.buf = b"\n".join(lines[n:]) if len(lines) > n else b""
        return [json.loads(line) for line in lines[:n] if line]

    def reply(self, data: bytes) -> dict:
        self.send(data)
        (only,) = self.replies(1)
        return only

    def closed_by_server(self) -> bool:
        """Poll until the server closes this connection; False if it never does."""
        for _ in range(MAX_POLLS):
            self._read()
            if self.eof:
                return True
            self.h.poll()
        return False

    def close(self) -> None:
        self.sock.close()


def assert_serves(h: Harness) -> None:
    """A fresh, well-behaved client gets its status reply."""
    conn = Conn(h)
    try:
        reply = conn.reply(b'{"cmd": "status"}\n')
        assert reply["ok"] is True and reply["status"]["state"] == "balancing"
    finally:
        conn.close()


# ----- round trips ---------------------------------------------------------------------
def test_status_round_trip(harness: Harness) -> None:
    reply = harness.run_request({"cmd": "status"})
    assert reply["ok"] is True
    assert reply["status"]["state"] == "balancing"
    assert reply["status"]["t"] == 1.5
    # NaN and infinities are not JSON: they travel as null.
    assert reply["status"]["alpha"] is None
    assert reply["status"]["timing"]["latency_us_p99"] is None
    assert harness.stops == []


def test_stop_round_trip(harness: Harness) -> None:
    assert harness.run_request({"cmd": "stop"}) == {"ok": True}
    assert harness.stops == [STOP_REASON] == ["stop requested over the control socket"]


def test_several_requests_on_one_connection(harness: Harness) -> None:
    conn = Conn(harness)
    conn.send(b'{"cmd":"status"}\n\n{"cmd":"stop"}\r\n')
    status, stop = conn.replies(2)
    assert status["ok"] and stop == {"ok": True}
    conn.close()


def test_final_request_without_newline_before_shutdown(harness: Harness) -> None:
    conn = Conn(harness)
    conn.send(b'{"cmd": "status"}')
    conn.sock.shutdown(socket.SHUT_WR)
    (reply,) = conn.replies(1)
    assert reply["ok"] is True
    assert conn.closed_by_server()
    assert harness.server.client_count == 0


def test_requests_per_poll_are_bounded(path: str) -> None:
    h = Harness(path, ServerLimits(max_requests_per_poll=2))
    with h.server:
        conn = Conn(h)
        conn.send(b'{"cmd":"status"}\n' * 5)
        h.poll()   # accept
        h.poll()   # read and answer at most two
        conn._read()
        assert conn.buf.count(b"\n") == 2
        assert len(conn.replies(5)) == 5  # the rest follow on later ticks
        conn.close()


# ----- the socket file -----------------------------------------------------------------
def test_socket_mode_is_0660_whatever_the_umask(path: str) -> None:
    old = os.umask(0o077)
    try:
        h = Harness(path)
        h.server.open()
    finally:
        os.umask(old)
    try:
        st = os.stat(path)
        assert stat.S_ISSOCK(st.st_mode)
        assert stat.S_IMODE(st.st_mode) == 0o660
    finally:
        h.server.close()


def test_parent_directory_is_created(sock_dir: Path) -> None:
    path = str(sock_dir / "a" / "b" / "c.sock")
    with Harness(path).server:
        assert os.path.exists(path)


def test_close_unlinks_the_socket(path: str) -> None:
    h = Harness(path)
    h.server.open()
    h.server.close()
    assert not os.path.exists(path)
    h.server.close()  # idempotent


def test_stale_socket_from_a_crash_is_replaced(path: str) -> None:
    os.makedirs(os.path.dirname(path))
    crashed = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    crashed.bind(path)
    crashed.listen(1)
    crashed.close()  # the file stays, nobody listens: what a SIGKILLed daemon leaves
    assert stat.S_ISSOCK(os.stat(path).st_mode)
    h = Harness(path)
    with h.server:
        assert_serves(h)


def test_second_server_on_a_live_path_is_refused(harness: Harness) -> None:
    second = Harness(harness.path)
    with pytest.raises(AlreadyRunningError) as info:
        second.server.open()
    assert str(info.value) == f"another rip-daemon is already running on {harness.path}"
    assert os.path.exists(harness.path)  # the refused one removed nothing
    assert_serves(harness)


def test_a_file_that_is_not_a_socket_is_not_replaced(path: str) -> None:
    os.makedirs(os.path.dirname(path))
    Path(path).write_text("precious\n")
    with pytest.raises(SocketPathError, match="exists and is not a socket"):
        Harness(path).server.open()
    assert Path(path).read_text() == "precious\n"


def test_close_leaves_a_socket_file_that_is_not_ours(path: str) -> None:
    first = Harness(path)
    first.server.open()
    os.unlink(path)                  # someone removed ours and started another daemon
    second = Harness(path)
    second.server.open()
    first.server.close()
    assert os.path.exists(path)
    assert_serves(second)
    second.server.close()
    assert not os.path.exists(path)


def test_path_too_long_is_a_clear_error(sock_dir: Path) -> None:
    path = str(sock_dir / ("x" * 120) / "c.sock")
    with pytest.raises(SocketPathError, match="cannot create the control socket"):
        Harness(path).server.open()


def test_poll_is_a_no_op_before_open_and_after_close(path: str) -> None:
    h = Harness(path)
    h.poll()
    h.server.open()
    h.server.close()
    h.poll()


# ----- bad requests ----------------------------------------------------------------------
@pytest.mark.parametrize("line, error", [
    (b"{not json\n", "malformed JSON"),
    (b"\xff\xfe\xfa\n", "malformed JSON"),
    (b"[" * 3000 + b"\n", "malformed JSON"),
    (b'["status"]\n', "must be a JSON object"),
    (b'{"command": "status"}\n', 'missing "cmd"'),
    (b'{"cmd": 3}\n', 'missing "cmd"'),
    (b'{"cmd": "reboot"}\n', "unknown command 'reboot'; known commands: status, stop"),
])
def test_bad_request_gets_an_error_and_the_connection_stays_usable(
        harness: Harness, line: bytes, error: str) -> None:
    conn = Conn(harness)
    reply = conn.reply(line)
    assert reply["ok"] is False and error in reply["error"]
    assert conn.reply(b'{"cmd": "status"}\n')["ok"] is True
    assert harness.stops == []
    conn.close()


def test_oversized_request_gets_an_error_and_is_closed(harness: Harness) -> None:
    conn = Conn(harness)
    reply = conn.reply(b'{"cmd": "status", "pad": "' + b"x" * 5000 + b'"}\n')
    assert reply == {"ok": False, "error": "request too long (limit 4096 bytes per line)"}
    assert conn.closed_by_server()
    assert_serves(harness)


def test_request_of_exactly_the_limit_is_accepted(harness: Harness) -> None:
    head = b'{"cmd": "status", "pad": "'
    line = head + b"x" * (4096 - len(head) - 2) + b'"}'
    assert len(line) == 4096
    assert Conn(harness).reply(line + b"\n")["ok"] is True


def test_endless_garbage_without_newline_is_bounded(harness: Harness) -> None:
    conn = Conn(harness)
    chunk = b"g" * 1024
    polls = 0
    while not conn.eof and polls < MAX_POLLS:
        try:
            conn.sock.send(chunk)   # keeps sending, never a newline
        except (BlockingIOError, BrokenPipeError, ConnectionResetError):
            pass
        harness.poll()
        conn._read()
        polls += 1
    assert conn.eof, "the server never dropped a client sending garbage forever"
    # 4096 bytes read per tick: dropped within a few ticks of the limit, not after a flood.
    assert polls <= 10
    assert b"request too long" in conn.buf
    assert_serves(harness)


def test_client_that_never_reads_is_dropped(path: str) -> None:
    h = Harness(path, ServerLimits(max_output_bytes=8192, max_requests_per_poll=8))
    with h.server:
        lazy = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        lazy.connect(path)
        lazy.setblocking(False)
        request_line = b'{"cmd": "status"}\n'
        for _ in range(20 * MAX_POLLS):
            try:
                lazy.send(request_line * 16)
            except (BlockingIOError, BrokenPipeError, ConnectionResetError):
                pass
            h.poll()
            if h.server.counters["dropped"]:
                break
        assert h.server.counters["dropped"] == 1
        assert h.server.client_count == 0
        assert_serves(h)
        lazy.close()


def test_too_many_clients(path: str) -> None:
    h = Harness(path, ServerLimits(max_clients=2))
    with h.server:
        first, second = Conn(h), Conn(h)
        h.poll()
        assert h.server.client_count == 2
        third = Conn(h)
        assert third.closed_by_server()
        assert b"too many clients (limit 2)" in third.buf
        assert first.reply(b'{"cmd": "status"}\n')["ok"] is True
        assert second.reply(b'{"cmd": "status"}\n')["ok"] is True
        first.close()
        assert h.server.client_count == 2  # not noticed until polled
        for _ in range(5):
            h.poll()
        assert h.server.client_count == 1
        assert_serves(h)


def test_accepts_per_poll_are_bounded(path: str) -> None:
    h = Harness(path, ServerLimits(max_accepts_per_poll=2, max_clients=8))
    with h.server:
        conns = [Conn(h) for _ in range(5)]
        h.poll()
        assert h.server.client_count == 2
        h.poll(2)
        assert h.server.client_count == 5
        for c in conns:
            c.close()


def test_idle_client_is_dropped(harness: Harness) -> None:
    idle = Conn(harness)
    busy = Conn(harness)
    harness.poll()
    harness.now.t += 20.0
    assert busy.reply(b'{"cmd": "status"}\n')["ok"] is True   # activity resets its clock
    harness.now.t += 15.0   # idle: 35 s; busy: 15 s
    harness.poll()
    assert idle.closed_by_server()
    assert b"idle for more than 30 s" in idle.buf
    assert busy.reply(b'{"cmd": "status"}\n')["ok"] is True


def test_status_that_raises_is_an_error_reply(path: str) -> None:
    def broken() -> dict:
        raise RuntimeError("no status yet")
    h = Harness(path, status=broken)
    with h.server:
        reply = Conn(h).reply(b'{"cmd": "status"}\n')
        assert reply == {"ok": False, "error": "status failed: RuntimeError: no status yet"}


# ----- the client side -----------------------------------------------------------------
def test_request_when_no_daemon_exists(path: str) -> None:
    with pytest.raises(NotRunningError) as info:
        request(path, {"cmd": "status"})
    assert isinstance(info.value, ConnectionError)
    assert str(info.value) == f"no rip-daemon is running: {path} does not exist"


def test_request_on_a_stale_socket(path: str) -> None:
    os.makedirs(os.path.dirname(path))
    dead = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    dead.bind(path)
    dead.close()
    with pytest.raises(NotRunningError, match=f"no rip-daemon is listening on {path}"):
        request(path, {"cmd": "status"})


def test_request_that_is_never_answered_times_out(harness: Harness) -> None:
    # Nobody polls the server: the connection is queued but never answered.
    with pytest.raises(ClientError, match="did not answer within 0.05 s"):
        request(harness.path, {"cmd": "status"}, timeout_s=0.05)


def test_request_too_large_is_refused_locally(harness: Harness) -> None:
    with pytest.raises(ClientError, match="request too long"):
        request(harness.path, {"cmd": "status", "pad": "x" * 5000})
