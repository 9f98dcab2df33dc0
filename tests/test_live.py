"""Live telemetry (issue 12 section 1): the Foxglove server through a real WebSocket client that
speaks its protocol, PlotJuggler's UDP datagrams, and a stalled publisher never holding up the
loop (its drops are counted)."""

from __future__ import annotations

import asyncio
import json
import socket
import struct

import time
from types import SimpleNamespace

import pytest
import yaml

from rip_daemon.config import parse_config
from rip_daemon.schema import ConfigError
from rip_daemon.safety.faults import State
from rip_daemon.service.live import LiveConfig, LiveTelemetry
from tests.conftest import REPO
from tests.daemon_helpers import cli, spawn, stopped_event, telemetry, wait_for_state, write_config

PERIOD = 0.005


def live_config(tmp_path, live: dict):
    cfg = write_config(tmp_path)
    data = yaml.safe_load(cfg.read_text())
    data["telemetry"]["live"] = live
    cfg.write_text(yaml.safe_dump(data))
    return cfg


def consecutive(ts: list[float]) -> bool:
    return all(abs((b - a) - PERIOD) < 1e-6 for a, b in zip(ts, ts[1:]))


async def _foxglove_client(url: str, want: int) -> tuple[dict, list[dict], list[dict]]:
    import websockets

    channels: dict[int, str] = {}
    states: list[dict] = []
    events: list[dict] = []
    async with websockets.connect(url, subprotocols=["foxglove.sdk.v1"]) as ws:
        info = None
        deadline = time.monotonic() + 20
        while len(states) < want and time.monotonic() < deadline:
            frame = await asyncio.wait_for(ws.recv(), timeout=10)
            if isinstance(frame, str):
                msg = json.loads(frame)
                if msg["op"] == "serverInfo":
                    info = msg
                elif msg["op"] == "advertise":
                    subs = []
                    for ch in msg["channels"]:
                        channels[ch["id"]] = ch
                        subs.append({"id": ch["id"] + 100, "channelId": ch["id"]})
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                continue
            assert frame[0] == 1  # opcode: message data
            sub_id, log_time = struct.unpack_from("<IQ", frame, 1)
            payload = json.loads(frame[13:])
            topic = channels[sub_id - 100]["topic"]
            (states if topic == "/rip/state" else events).append({**payload, "log_time_ns": log_time})
    return {"info": info, "channels": channels}, states, events


def test_a_foxglove_client_subscribes_and_decodes_every_tick(tmp_path):
    cfg = live_config(tmp_path, {"foxglove": {"host": "127.0.0.1", "port": 0}})
    sock = tmp_path / "control.sock"
    daemon = spawn("start", "--config", str(cfg), "--duration", "6")
    try:
        st = wait_for_state(sock, ("waiting_upright", "balancing"))
        url = next(e for e in st["telemetry"]["live"] if e.startswith("foxglove")).split(" ", 1)[1]
        meta, states, events = asyncio.run(_foxglove_client(url, want=300))
    finally:
        out, err = daemon.communicate(timeout=30)
    assert daemon.returncode == 0, err
    topics = {ch["topic"]: ch for ch in meta["channels"].values()}
    assert set(topics) == {"/rip/state", "/rip/events"}
    assert topics["/rip/state"]["encoding"] == "json" and topics["/rip/state"]["schemaEncoding"] == "jsonschema"
    assert "alpha_dot_hat" in json.loads(topics["/rip/state"]["schema"])["properties"]
    assert len(states) >= 300
    ts = [m["t"] for m in states]
    gaps = [round((b - a) / PERIOD) for a, b in zip(ts, ts[1:])]
    assert all(g >= 1 and abs((b - a) - g * PERIOD) < 1e-6 for g, a, b in zip(gaps, ts, ts[1:]))  # whole ticks, in order
    # every tick is published; on this shared 2-core VM the SDK may drop a few for a client that
    # falls behind (its backlog is what keeps the loop from waiting), so allow 5 %
    assert len(ts) >= 0.95 * (round((ts[-1] - ts[0]) / PERIOD) + 1), "ticks missing from /rip/state"
    for m in states[:5]:
        assert set(m) >= {"t", "r", "alpha", "beta", "alpha_dot_hat", "beta_dot_hat", "u", "state", "timestamp"}
        assert m["log_time_ns"] == int(m["timestamp"] * 1e9)  # the sample's own time, not when it was sent
    rows = telemetry(tmp_path)
    by_t = {round(float(r["t"]), 4): r for r in rows}
    for m in states[::50]:  # the same numbers as the CSV row of that tick
        row = by_t[round(m["t"], 4)]
        assert m["alpha"] == pytest.approx(float(row["alpha"]), abs=1e-6) and m["state"] == row["state"]
    assert len(rows) == stopped_event(err)["ticks"]


def test_events_topic_carries_state_changes(tmp_path):
    cfg = live_config(tmp_path, {"foxglove": {"port": 0}})
    sock = tmp_path / "control.sock"
    daemon = spawn("start", "--config", str(cfg), "--duration", "4")
    try:
        st = wait_for_state(sock, ("waiting_upright",))
        url = next(e for e in st["telemetry"]["live"] if e.startswith("foxglove")).split(" ", 1)[1]
        # the client connects while waiting; balancing engages at about 0.5 s (engage_hold)
        _, _, events = asyncio.run(_foxglove_client(url, want=250))
    finally:
        daemon.communicate(timeout=30)
    assert any(e["kind"] == "state" and "-> balancing" in e["text"] for e in events), events


def test_udp_datagrams_batch_ticks_with_their_own_timestamps(tmp_path):
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(10)
    port = rx.getsockname()[1]
    cfg = live_config(tmp_path, {"udp": f"127.0.0.1:{port}", "udp_batch": 5})
    daemon = spawn("start", "--config", str(cfg), "--duration", "3")
    batches = []
    try:
        while len(batches) < 60:
            data, _ = rx.recvfrom(65536)
            batches.append(json.loads(data))
    finally:
        daemon.communicate(timeout=30)
        rx.close()
    assert daemon.returncode == 0
    assert all(isinstance(b, list) and len(b) == 5 for b in batches)
    samples = [s for b in batches for s in b]
    assert consecutive([s["t"] for s in samples])
    stamps = [s["timestamp"] for s in samples]
    assert all(b - a == pytest.approx(PERIOD, abs=1e-6) for a, b in zip(stamps, stamps[1:]))
    assert abs(stamps[0] - time.time()) < 60  # wall-clock seconds, what PlotJuggler plots against


def test_a_stalled_publisher_never_holds_up_the_loop_and_its_drops_are_counted():
    import os
    import signal

    live = LiveTelemetry(LiveConfig(udp="127.0.0.1:9", queue=50))
    live.start()
    os.kill(live._proc.pid, signal.SIGSTOP)  # the publisher process stops reading: the pipe fills
    loop = SimpleNamespace(t=0.0, r=0.0, alpha=0.0, beta=0.0, u=0.0, last_latency_us=1.0, last_compute_us=2.0,
                           supervisor=SimpleNamespace(state=State.BALANCING), reference_segment=None,
                           controller=SimpleNamespace(alpha_dot_hat=0.0, beta_dot_hat=0.0),
                           driver=SimpleNamespace(), last_truth=None)
    try:
        for k in range(20000):  # far more than a pipe holds: every write returns at once
            loop.t = k * PERIOD
            live.poll(loop)
    finally:
        os.kill(live._proc.pid, signal.SIGCONT)
        live.close()
    assert live.queue_dropped > 10000 and live.dropped >= live.queue_dropped  # dropped and counted, not waited for
    assert live.failed is None


def test_bad_live_config_is_one_line_naming_the_key(tmp_path):
    text = (REPO / "config" / "quickstart.yaml").read_text().replace(
        "telemetry:\n", "telemetry:\n  live: {udp: 'plotjuggler'}\n")
    with pytest.raises(ConfigError, match=r"telemetry\.live\.udp: expected HOST:PORT"):
        parse_config(text)


def test_a_taken_foxglove_port_ends_the_start_before_the_device_opens(tmp_path):
    busy = socket.socket()
    busy.bind(("127.0.0.1", 0))
    busy.listen()
    port = busy.getsockname()[1]
    try:
        cfg = live_config(tmp_path, {"foxglove": {"host": "127.0.0.1", "port": port}})
        proc = cli("start", "--config", str(cfg), "--duration", "2")
    finally:
        busy.close()
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1 and "telemetry.live.foxglove: cannot serve" in proc.stderr
    assert not (tmp_path / "telemetry.csv").exists()  # the run never started



def test_a_long_event_is_shortened_and_still_json():
    import struct as _struct

    from rip_daemon.service.live_wire import EVENT, MAX_EVENT_BYTES, decode_event, encode_event

    record = encode_event({"t": 1.5, "kind": "fault", "text": "x" * 10000, "timestamp": 1.0})
    (length,) = _struct.unpack_from("<H", record, 1)
    assert record[:1] == EVENT.kind and len(record) == 3 + length and length <= MAX_EVENT_BYTES
    event = decode_event(record[3:])
    assert event["t"] == 1.5 and event["kind"] == "fault" and event["text"].endswith("...")


def test_a_publisher_that_dies_is_reported_and_the_loop_carries_on():
    import os
    import signal

    live = LiveTelemetry(LiveConfig(udp="127.0.0.1:9"))
    live.start()
    os.kill(live._proc.pid, signal.SIGKILL)
    live._proc.wait()
    loop = SimpleNamespace(t=0.0, r=0.0, alpha=0.0, beta=0.0, u=0.0, last_latency_us=1.0, last_compute_us=2.0,
                           supervisor=SimpleNamespace(state=State.BALANCING), reference_segment=None,
                           controller=SimpleNamespace(alpha_dot_hat=0.0, beta_dot_hat=0.0),
                           driver=SimpleNamespace(), last_truth=None)
    for k in range(10):
        loop.t = k * PERIOD
        live.poll(loop)  # the first write finds the pipe broken; none raises
    assert live.failed is not None and "ended" in live.failed
    live.close()
