"""Benchmark: does streaming to viewers cost the loop its timing? (issue 12 section 1)

In one run, rounds of the real `rip-daemon start` on the real-time sim alternate between no live
telemetry and both live outputs with their viewers attached: a Foxglove WebSocket client
subscribed to /rip/state and /rip/events (the foxglove.sdk.v1 protocol, decoding every message)
and a UDP receiver for the PlotJuggler datagrams. Each round reports the daemon's own loop latency
(a tick's start minus its deadline) p99; the goal is that the streaming rounds' median p99 is
within 1.2x of the plain rounds'. Also reported: what the viewers received and what was dropped.
Prints JSON. Do not run it beside other heavy work: the machine is shared.

    python benchmarks/live_latency.py [--rounds 3] [--seconds 20]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import socket
import statistics
import struct
import sys
import tempfile
import threading
import time
from pathlib import Path

import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _daemon_run import final_log, start_daemon, write_config  # noqa: E402

GOAL_RATIO = 1.2


def status(sock: Path) -> dict | None:
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from rip_daemon.service.control_socket import ControlSocketError, request

    try:
        return request(str(sock), {"cmd": "status"}, timeout_s=1.0).get("status")
    except ControlSocketError:
        return None


class Viewers:
    """A Foxglove client and a UDP receiver, each on its own thread, counting what they get."""

    def __init__(self, udp: socket.socket) -> None:
        self.udp = udp
        self.fox_messages = 0
        self.udp_samples = 0
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []

    def start(self, url: str) -> None:
        self._threads = [threading.Thread(target=self._udp_loop, daemon=True),
                         threading.Thread(target=lambda: asyncio.run(self._fox(url)), daemon=True)]
        for t in self._threads:
            t.start()

    def stop(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(timeout=5)

    def _udp_loop(self) -> None:
        self.udp.settimeout(0.2)
        while not self._stop.is_set():
            try:
                data, _ = self.udp.recvfrom(65536)
            except (socket.timeout, OSError):
                continue
            batch = json.loads(data)
            self.udp_samples += len(batch) if isinstance(batch, list) else 1

    async def _fox(self, url: str) -> None:
        import websockets

        try:
            async with websockets.connect(url, subprotocols=["foxglove.sdk.v1"]) as ws:
                while not self._stop.is_set():
                    try:
                        frame = await asyncio.wait_for(ws.recv(), timeout=0.5)
                    except asyncio.TimeoutError:
                        continue
                    if isinstance(frame, str):
                        msg = json.loads(frame)
                        if msg["op"] == "advertise":
                            await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                                {"id": ch["id"], "channelId": ch["id"]} for ch in msg["channels"]]}))
                    elif frame[0] == 1:
                        struct.unpack_from("<IQ", frame, 1)
                        json.loads(frame[13:])
                        self.fox_messages += 1
        except Exception:  # the daemon went away at the end of the round
            return


def one_round(workdir: Path, seconds: float, live: bool) -> dict:
    cfg = write_config(workdir)
    udp = None
    if live:
        udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        udp.bind(("127.0.0.1", 0))
        data = yaml.safe_load(cfg.read_text())
        data["telemetry"]["live"] = {"foxglove": {"host": "127.0.0.1", "port": 0},
                                     "udp": f"127.0.0.1:{udp.getsockname()[1]}"}
        cfg.write_text(yaml.safe_dump(data))
    daemon = start_daemon(cfg, seconds)
    viewers = None
    dropped = None
    try:
        sock = workdir / "control.sock"
        deadline = time.monotonic() + 20
        st = None
        while time.monotonic() < deadline and st is None:
            st = status(sock)
            time.sleep(0.05)
        if live and st is not None:
            url = next(e for e in st["telemetry"]["live"] if e.startswith("foxglove")).split(" ", 1)[1]
            viewers = Viewers(udp)  # type: ignore[arg-type]
            viewers.start(url)
        time.sleep(max(0.0, seconds - 1.0))
        late = status(sock)
        dropped = late["telemetry"]["dropped"] if late else None
        _out, err = daemon.communicate(timeout=seconds + 30)
    finally:
        if daemon.poll() is None:
            daemon.kill()
        if viewers is not None:
            viewers.stop()
        if udp is not None:
            udp.close()
    event = final_log(err)
    return {"live": live, "exit": daemon.returncode, "ticks": event["ticks"], "overruns": event["overruns"],
            "latency_us_p99": event["latency_us_p99"], "dropped": dropped,
            "foxglove_messages": viewers.fox_messages if viewers else None,
            "udp_samples": viewers.udp_samples if viewers else None}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--seconds", type=float, default=20.0)
    args = ap.parse_args()
    rounds = []
    for i in range(args.rounds):
        for live in (False, True):
            with tempfile.TemporaryDirectory() as tmp:
                rounds.append(one_round(Path(tmp), args.seconds, live))
            print(f"round {i + 1}/{args.rounds} live={live}: p99 {rounds[-1]['latency_us_p99']} us", file=sys.stderr)
    plain = [r["latency_us_p99"] for r in rounds if not r["live"]]
    live = [r["latency_us_p99"] for r in rounds if r["live"]]
    ratio = statistics.median(live) / statistics.median(plain)
    print(json.dumps({
        "benchmark": "live_latency", "rounds": args.rounds, "seconds": args.seconds, "cores": os.cpu_count(),
        "p99_us_plain_median": statistics.median(plain), "p99_us_live_median": statistics.median(live),
        "ratio_live_over_plain": round(ratio, 3), "goal_ratio": GOAL_RATIO, "meets_goal": ratio <= GOAL_RATIO,
        "runs": rounds,
    }, indent=2))


if __name__ == "__main__":
    main()
