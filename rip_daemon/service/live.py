"""Live telemetry for viewers (config `telemetry.live`): a Foxglove WebSocket server with topics
`/rip/state` (every tick) and `/rip/events` (state changes, faults, reference steps, moves), and
PlotJuggler's UDP JSON streaming, a few ticks per datagram.

Nothing in a tick waits on a socket: the loop's poll only appends the tick's values to a bounded
queue (a deque) and the events to another; a publisher thread turns them into messages. When the
thread falls behind by `queue` ticks the oldest are dropped and counted (`status --json`
`telemetry.dropped`), as are UDP datagrams the kernel would not take at once. The Foxglove server
(foxglove-sdk, Rust) keeps its own per-client backlog and drops a slow client's oldest messages.
"""

from __future__ import annotations

import json
import math
import socket
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Optional

from rip_daemon.errors import UsageError

STATE_FIELDS = ("t", "r", "alpha", "beta", "alpha_dot_hat", "beta_dot_hat", "u", "state", "latency_us",
                "compute_us", "alpha_true", "beta_true", "alpha_dot_true", "beta_dot_true")
_NUMBER = {"type": ["number", "null"]}
STATE_SCHEMA = {
    "title": "rip.State", "type": "object",
    "properties": {**{k: _NUMBER for k in STATE_FIELDS if k != "state"}, "state": {"type": "string"},
                   "timestamp": {"type": "number", "description": "the tick's wall-clock time, s since the epoch"}},
}
EVENT_SCHEMA = {
    "title": "rip.Event", "type": "object",
    "properties": {"t": {"type": "number"}, "kind": {"type": "string"}, "text": {"type": "string"},
                   "timestamp": {"type": "number"}},
}
_IDLE_S = 0.01  # how long the publisher sleeps when there is nothing to send
EVENT_QUEUE = 1000


@dataclass(frozen=True)
class FoxgloveConfig:
    """Where the Foxglove WebSocket server listens."""

    host: str = "127.0.0.1"
    port: int = field(default=8765, metadata={"non_negative": True, "max": 65535})


@dataclass(frozen=True)
class LiveConfig:
    """`telemetry.live`: where to stream the run while it runs (both optional)."""

    foxglove: Optional[FoxgloveConfig] = None
    udp: Optional[str] = None   # HOST:PORT of PlotJuggler's UDP server
    udp_batch: int = field(default=10, metadata={"positive": True, "max": 200})  # ticks per datagram
    queue: int = field(default=2000, metadata={"positive": True, "max": 1_000_000})  # ticks the publisher may lag


def parse_host_port(text: str, key: str = "telemetry.live.udp") -> tuple[str, int]:
    """`HOST:PORT` -> (host, port), or ValueError naming the key."""
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"{key}: expected HOST:PORT with a port 1-65535, got {text!r}")
    return host.strip("[]"), int(port)


class LiveTelemetry:
    """A loop `Service`: queues each tick, and a thread publishes to Foxglove and UDP."""

    def __init__(self, config: LiveConfig) -> None:
        self.config = config
        self.queue_dropped = 0   # ticks the loop found no room for (the loop thread counts these)
        self.events_dropped = 0  # events likewise
        self.send_dropped = 0    # samples in datagrams the kernel would not take (the publisher counts these)
        self.failed: Optional[str] = None  # the publisher's end, if it died
        self.sent = 0
        self._samples: deque[tuple] = deque(maxlen=config.queue)  # appending to a full one drops the oldest
        self._events: deque[dict[str, Any]] = deque(maxlen=EVENT_QUEUE)
        self._udp_target = parse_host_port(config.udp) if config.udp else None
        self._udp: Optional[socket.socket] = None
        self._server: Any = None
        self._state_channel: Any = None
        self._event_channel: Any = None
        self._thread: Optional[threading.Thread] = None
        self._stop = threading.Event()
        self._wake = threading.Event()
        self._epoch = time.time() - time.monotonic()  # wall clock = monotonic + this
        self._t0_mono: Optional[float] = None

    @property
    def dropped(self) -> int:
        """Everything a viewer path dropped: no room in the queues, datagrams not taken."""
        return self.queue_dropped + self.events_dropped + self.send_dropped

    @property
    def endpoints(self) -> list[str]:
        """Where it streams, for status and the start log."""
        out = []
        if self._server is not None:
            out.append(f"foxglove ws://{self.config.foxglove.host}:{self._server.port}")  # type: ignore[union-attr]
        if self._udp_target is not None:
            out.append(f"udp {self._udp_target[0]}:{self._udp_target[1]}")
        return out

    @property
    def port(self) -> Optional[int]:
        """The Foxglove server's port (the real one when the config asked for 0)."""
        return self._server.port if self._server is not None else None

    def start(self) -> None:
        """Open the Foxglove server and the UDP socket, start the publisher thread."""
        if self.config.foxglove is not None:
            try:
                import foxglove
            except ImportError:
                raise UsageError("telemetry.live.foxglove needs the foxglove-sdk package: "
                                 "pip install 'rip-daemon[live]'") from None
            fg = self.config.foxglove
            try:
                self._server = foxglove.start_server(name="rip-daemon", host=fg.host, port=fg.port)
            except Exception as exc:  # the SDK's own error type; a taken port, a bad host
                raise UsageError(f"telemetry.live.foxglove: cannot serve on {fg.host}:{fg.port} ({exc})") from None
            self._state_channel = foxglove.Channel("/rip/state", schema=STATE_SCHEMA, message_encoding="json")
            self._event_channel = foxglove.Channel("/rip/events", schema=EVENT_SCHEMA, message_encoding="json")
        if self._udp_target is not None:
            try:  # resolved once: no name lookup in the publisher's way
                family, _, _, _, address = socket.getaddrinfo(*self._udp_target, type=socket.SOCK_DGRAM)[0]
            except OSError as exc:
                raise UsageError(f"telemetry.live.udp: cannot resolve {self.config.udp} ({exc})") from None
            self._udp = socket.socket(family, socket.SOCK_DGRAM)
            self._udp.setblocking(False)
            self._udp_address = address
        self._thread = threading.Thread(target=self._run, name="rip-live", daemon=True)
        self._thread.start()

    # ----- the loop's side: O(1), no I/O -----------------------------------------------------
    def poll(self, loop: Any) -> None:
        """Queue this tick (a Service: called once per tick, after the write)."""
        if self._thread is None:
            return
        if self._t0_mono is None:
            self._t0_mono = time.monotonic() - loop.t
        ctrl = loop.controller
        truth = loop.driver.ground_truth() if hasattr(loop.driver, "ground_truth") else (None, None, None, None)
        if len(self._samples) == self.config.queue:
            self.queue_dropped += 1  # the append below pushes the oldest out (deque maxlen: no race)
        self._samples.append((loop.t, loop.r, loop.alpha, loop.beta, ctrl.alpha_dot_hat, ctrl.beta_dot_hat,
                              loop.u, str(loop.supervisor.state), loop.last_latency_us, loop.last_compute_us,
                              *truth))

    def event(self, t: float, kind: str, text: str) -> None:
        """Queue an event for `/rip/events` (state change, fault, reference change, move)."""
        if len(self._events) == EVENT_QUEUE:
            self.events_dropped += 1
        self._events.append({"t": t, "kind": kind, "text": text})

    def close(self) -> None:
        """Publish what is queued, stop the thread and the server."""
        if self._thread is not None:
            self._stop.set()
            self._wake.set()
            self._thread.join(timeout=5.0)
            self._thread = None
        for channel in (self._state_channel, self._event_channel):
            if channel is not None:
                channel.close()
        self._state_channel = self._event_channel = None
        if self._server is not None:
            self._server.stop()
            self._server = None
        if self._udp is not None:
            self._udp.close()
            self._udp = None

    # ----- the publisher thread ---------------------------------------------------------------
    def _run(self) -> None:
        try:
            self._publish()
        except Exception as exc:  # noqa: BLE001 - said in status (telemetry.live_failed), never silent
            self.failed = f"{type(exc).__name__}: {exc}"

    def _publish(self) -> None:
        batch: list[dict[str, Any]] = []
        while True:
            stopping = self._stop.is_set()
            moved = False
            while self._events:
                self._publish_event(self._events.popleft())
                moved = True
            while self._samples:
                message = self._message(self._samples.popleft())
                if self._state_channel is not None:
                    self._state_channel.log(message, log_time=int(message["timestamp"] * 1e9))
                batch.append(message)
                if len(batch) >= self.config.udp_batch:
                    self._send_udp(batch)
                    batch = []
                moved = True
            if stopping:
                if batch:
                    self._send_udp(batch)
                return
            if not moved:
                self._wake.wait(_IDLE_S)
                self._wake.clear()

    def _message(self, sample: tuple) -> dict[str, Any]:
        msg = {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in zip(STATE_FIELDS, sample)}
        msg["timestamp"] = self._epoch + (self._t0_mono or 0.0) + sample[0]
        return msg

    def _publish_event(self, event: dict[str, Any]) -> None:
        event["timestamp"] = self._epoch + (self._t0_mono or time.monotonic()) + event["t"]
        if self._event_channel is not None:
            self._event_channel.log(event, log_time=int(event["timestamp"] * 1e9))

    def _send_udp(self, batch: list[dict[str, Any]]) -> None:
        if self._udp is None:
            return
        data = json.dumps(batch if len(batch) > 1 else batch[0], separators=(",", ":")).encode()
        try:
            self._udp.sendto(data, self._udp_address)
            self.sent += 1
        except OSError:  # a full buffer (or, on loopback, nobody listening): drop it, count it
            self.send_dropped += len(batch)
