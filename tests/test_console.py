"""A console that explains itself (issue 12 section 4): human log lines on a terminal, JSON for the
journal, an event at each reference change, and a hint once a second while waiting."""

from __future__ import annotations

import json
import os
import pty
import select
import subprocess
import sys
import time

from rip_daemon.run.clock import VirtualClock
from rip_daemon.run.session import build_session, with_sim_driver
from rip_daemon.safety.supervisor import Supervisor
from rip_daemon.service.console import ConsoleEvents, waiting_hint
from rip_daemon.service.logs import round_numbers
from tests.conftest import REPO, with_sim
from tests.daemon_helpers import cli, write_config


class Recorder:
    def __init__(self):
        self.events = []

    def info(self, event, **fields):
        self.events.append((event, fields))


def test_each_reference_change_is_an_event_and_waiting_gives_a_hint_a_second(paper_config):
    log = Recorder()
    config = with_sim(with_sim_driver(paper_config), held_until=2.5)  # held upright: waits 0.5 s, then engages
    session = build_session(config, VirtualClock(), services=[ConsoleEvents(log, hints=True)])
    session.run(45.0)
    refs = [f for e, f in log.events if e == "reference"]
    assert [r["change"] for r in refs] == [1, 2, 3, 4]
    assert [round(r["to_rad"], 4) for r in refs] == [0.7854, 0.0, -1.0472, 1.5708]  # the levels, unrounded
    hints = [f["hint"] for e, f in log.events if e == "waiting"]
    assert 1 <= len(hints) <= 2 and all("balancing engages" in h and "0.5 s" in h for h in hints)


def test_no_hints_for_the_journal(paper_config):
    log = Recorder()
    config = with_sim(with_sim_driver(paper_config), held_until=2.5)
    build_session(config, VirtualClock(), services=[ConsoleEvents(log, hints=False)]).run(3.0)
    assert not [e for e, _ in log.events if e == "waiting"]


def test_the_hint_says_what_it_waits_for(paper_config):
    sup = Supervisor(paper_config.limits, 0.005)
    text = waiting_hint(sup, 0.0, 0.42)
    assert "|beta| 0.42 rad from upright" in text and "below 0.1 rad held nearly still for 0.5 s" in text
    assert waiting_hint(sup, 0.0, 0.02).startswith("waiting: upright (|beta| 0.02 rad); balancing engages once")
    assert "swing-up" not in text and "no reading" in waiting_hint(sup, 0.0, float("nan"))
    from rip_daemon.config import SwingUpConfig

    swinging = Supervisor(paper_config.limits, 0.005, swing_up=SwingUpConfig())
    text = waiting_hint(swinging, 2.0, 3.0)
    assert "0.14 rad from the bottom" in text and "|alpha| 2.00 rad under 1.75 rad" in text


def test_numbers_are_rounded_for_a_person():
    out = round_numbers(None, "info", {"event": "x", "t": 1.23456789, "K": [-3.872983346, 49.926312], "n": 3})
    assert out == {"event": "x", "t": 1.235, "K": [-3.873, 49.93], "n": 3}


def test_start_on_a_terminal_is_human_and_in_the_journal_json(tmp_path):
    cfg = write_config(tmp_path, realtime=True, extra_sim={"held_until": 2.0}, steps=[{"at": 0.5, "amplitude": 0.2}])
    master, slave = pty.openpty()
    proc = subprocess.Popen([sys.executable, "-m", "rip_daemon", "start", "--config", str(cfg), "--duration", "3"],
                            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=slave, cwd=REPO)
    os.close(slave)
    seen = b""
    end = time.monotonic() + 30
    while time.monotonic() < end:
        ready, _, _ = select.select([master], [], [], 0.5)
        if ready:
            try:
                chunk = os.read(master, 65536)
            except OSError:
                break
            if not chunk:
                break
            seen += chunk
        elif proc.poll() is not None:
            break
    proc.wait(timeout=30)
    os.close(master)
    text = seen.decode(errors="replace")
    assert proc.returncode == 0, text
    lines = [line for line in text.splitlines() if line.strip()]
    assert not any(line.lstrip().startswith("{") for line in lines)  # no JSON on a terminal
    assert "waiting: upright" in text and "held nearly still" in text and "reference" in text
    assert "49.926312" not in text and "49.93" in text  # K, rounded
    journal = cli("start", "--config", str(cfg), "--duration", "1")  # stderr is a pipe: JSON, full precision
    records = [json.loads(line) for line in journal.stderr.splitlines() if line.startswith("{")]
    assert any(r.get("event") == "started" for r in records) and not any(r.get("event") == "waiting" for r in records)
