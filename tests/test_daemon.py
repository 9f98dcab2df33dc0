"""`rip-daemon start/stop/status/safe-off` end to end, as processes, through the real socket."""

from __future__ import annotations

import signal
import socket

import pytest

from tests.daemon_helpers import (cli, env_with, spawn, status, stopped_event, telemetry, wait_for_state,
                                  write_config)


def assert_clean_end(tmp_path, stderr_text, expect_state="stopped"):
    rows = telemetry(tmp_path)
    event = stopped_event(stderr_text)
    assert len(rows) == event["ticks"] == event["telemetry_rows"], "a telemetry row was lost"
    assert rows[-1]["state"] == expect_state and float(rows[-1]["u"]) == 0.0
    assert not (tmp_path / "control.sock").exists(), "the socket file was left behind"
    return rows, event


def test_lockstep_start_with_duration_ends_cleanly(tmp_path):
    cfg = write_config(tmp_path, realtime=False)
    proc = cli("start", "--config", str(cfg), "--duration", "8")
    assert proc.returncode == 0, proc.stderr
    rows, event = assert_clean_end(tmp_path, proc.stderr)
    assert event["ticks"] == 1601 and event["reason"] == "duration reached"
    assert "balancing" in {r["state"] for r in rows}
    assert "rip-daemon stopped (duration reached)" in proc.stdout


def test_status_then_stop_over_the_socket(tmp_path):
    cfg = write_config(tmp_path)
    sock = tmp_path / "control.sock"
    daemon = spawn("start", "--config", str(cfg))
    try:
        st = wait_for_state(sock, ("balancing",))
        for key in ("state", "t", "alpha", "beta", "u", "r", "fault", "timing", "missed_readings", "stuck_arm_probes"):
            assert key in st
        assert set(st["timing"]) >= {"rate_hz", "ticks", "overruns", "latency_us_p50", "latency_us_p99",
                                     "latency_us_max", "compute_us_p99"}
        shown = cli("status", "--socket", str(sock), "--json")
        assert shown.returncode == 0 and '"state": "balancing"' in shown.stdout
        by_config = cli("status", "--config", str(cfg), "--json")  # finds control.socket in the config
        assert by_config.returncode == 0 and '"state": "balancing"' in by_config.stdout, by_config.stderr
        stop = cli("stop", "--socket", str(sock))
        assert stop.returncode == 0, stop.stderr
        _, err = daemon.communicate(timeout=10)
    finally:
        if daemon.poll() is None:
            daemon.kill()
    assert daemon.returncode == 0, err
    rows, event = assert_clean_end(tmp_path, err)
    assert "control socket" in event["reason"]


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT, signal.SIGHUP])
def test_signal_ends_at_zero_volts_with_every_row(tmp_path, sig):
    cfg = write_config(tmp_path)
    daemon = spawn("start", "--config", str(cfg))
    try:
        wait_for_state(tmp_path / "control.sock", ("balancing",))
        daemon.send_signal(sig)
        _, err = daemon.communicate(timeout=10)
    finally:
        if daemon.poll() is None:
            daemon.kill()
    assert daemon.returncode == 0, err
    rows, event = assert_clean_end(tmp_path, err)
    assert event["reason"] == sig.name
    assert any(abs(float(r["u"])) > 0 for r in rows[:-1])


def test_second_start_on_the_same_socket_is_refused_without_touching_the_first(tmp_path):
    cfg = write_config(tmp_path)
    sock = tmp_path / "control.sock"
    first = spawn("start", "--config", str(cfg))
    try:
        wait_for_state(sock, ("balancing",))
        second = cli("start", "--config", str(cfg), "--duration", "1")
        assert second.returncode == 2
        assert "already running" in second.stderr and len(second.stderr.strip().splitlines()) == 1
        now = status(sock)
        assert now["state"] == "balancing", (now["fault"], now["timing"])
        cli("stop", "--socket", str(sock))
        first.communicate(timeout=10)
    finally:
        if first.poll() is None:
            first.kill()
    assert first.returncode == 0


def test_stale_socket_file_from_a_crash_is_replaced(tmp_path):
    cfg = write_config(tmp_path, realtime=False)
    stale = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    stale.bind(str(tmp_path / "control.sock"))
    stale.close()  # the file stays, nobody listens: what a crashed daemon leaves
    proc = cli("start", "--config", str(cfg), "--duration", "1")
    assert proc.returncode == 0, proc.stderr
    assert_clean_end(tmp_path, proc.stderr)


def test_a_driver_failure_keeps_zero_volts_and_start_exits_3_after_stop(tmp_path):
    cfg = write_config(tmp_path, faults=[{"at": 1.5, "kind": "read_error"}])
    sock = tmp_path / "control.sock"
    daemon = spawn("start", "--config", str(cfg))
    try:
        st = wait_for_state(sock, ("fault",))
        assert "read failed" in st["fault"] and st["u"] == 0.0
        assert wait_for_state(sock, ("fault",))["timing"]["ticks"] > st["timing"]["ticks"]  # still ticking, at 0 V
        cli("stop", "--socket", str(sock))
        _, err = daemon.communicate(timeout=10)
    finally:
        if daemon.poll() is None:
            daemon.kill()
    assert daemon.returncode == 3, err  # the driver failed: exit 3 (docs/design.md)
    rows, _ = assert_clean_end(tmp_path, err)
    first_fault = next(i for i, r in enumerate(rows) if r["state"] == "fault")
    assert all(float(r["u"]) == 0.0 for r in rows[first_fault:])


def test_notify_protocol_messages_reach_notify_socket(tmp_path):
    import threading

    listener = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    listener.bind(str(tmp_path / "notify.sock"))
    listener.settimeout(0.2)
    messages: list[str] = []
    done = threading.Event()

    def receive() -> None:  # read as systemd does, so the datagram queue never fills
        while not done.is_set():
            try:
                messages.append(listener.recv(4096).decode())
            except socket.timeout:
                continue

    reader = threading.Thread(target=receive)
    reader.start()
    cfg = write_config(tmp_path)
    env = env_with(NOTIFY_SOCKET=str(tmp_path / "notify.sock"), WATCHDOG_USEC="200000")
    try:
        proc = cli("start", "--config", str(cfg), "--duration", "2.5", env=env)
    finally:
        done.set()
        reader.join()
        listener.close()
    assert proc.returncode == 0, proc.stderr
    lines = [line for m in messages for line in m.splitlines()]
    assert lines.count("READY=1") == 1 and lines.count("STOPPING=1") == 1
    assert lines.index("READY=1") < lines.index("STOPPING=1")
    pings = [i for i, m in enumerate(lines) if m == "WATCHDOG=1"]
    assert len(pings) >= 10  # every 0.1 s for 2.5 s while healthy
    assert lines.index("READY=1") < pings[0] and pings[-1] < lines.index("STOPPING=1")
    assert any(m.startswith("STATUS=") and "balancing" in m for m in lines)


def test_safe_off_on_the_sim_and_on_an_absent_device(tmp_path):
    ok = cli("safe-off", "--config", str(write_config(tmp_path)))
    assert ok.returncode == 0 and "0 V" in ok.stdout
    absent = write_config(tmp_path, driver={"kind": "roboclaw", "roboclaw": {"port": "/dev/does-not-exist"}})
    bad = cli("safe-off", "--config", str(absent))
    assert bad.returncode == 3, bad.stderr
    assert len(bad.stderr.strip().splitlines()) == 1 and "/dev/does-not-exist" in bad.stderr


def test_stop_and_status_without_a_daemon_say_so(tmp_path):
    for verb in ("stop", "status"):
        proc = cli(verb, "--socket", str(tmp_path / "nothing.sock"))
        assert proc.returncode == 1
        assert len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr
        by_config = cli(verb, "--config", str(write_config(tmp_path)))
        assert by_config.returncode == 1 and str(tmp_path / "control.sock") in by_config.stderr


def test_the_default_socket_says_how_to_point_elsewhere():
    proc = cli("status", env=env_with(HOME="/nonexistent"))
    if proc.returncode == 0:
        pytest.skip("a daemon really runs on the default socket here")
    assert proc.returncode == 1 and "/run/rip-daemon/control.sock" in proc.stderr
    assert "--socket PATH or --config FILE" in proc.stderr


def test_start_on_a_virtual_clock_without_duration_is_refused(tmp_path):
    proc = cli("start", "--config", str(write_config(tmp_path, realtime=False)))
    assert proc.returncode == 2 and "--duration" in proc.stderr and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "control.sock").exists() and not (tmp_path / "telemetry.csv").exists()


def test_a_latched_safety_fault_exits_4(tmp_path):
    cfg = write_config(tmp_path, realtime=False, faults=[{"at": 2.0, "kind": "encoder_jump"}])
    proc = cli("start", "--config", str(cfg), "--duration", "4")
    assert proc.returncode == 4, proc.stderr
    rows, event = assert_clean_end(tmp_path, proc.stderr)
    assert "implausible reading" in event["fault"]
    assert "fault (latched, the motor was held at 0 V): implausible reading" in proc.stdout


def test_a_fall_that_was_recovered_is_said_to_be_so_with_exit_0(tmp_path):
    """Swing-up rig knocked over at 5 s: it swings up again by itself; the summary says it fell and
    recovered, not `fault: fall` beside exit 0."""
    import yaml

    from tests.conftest import REPO

    cfg = write_config(tmp_path, realtime=False)
    data = yaml.safe_load((REPO / "config" / "swing-up-sim.yaml").read_text())
    data["driver"]["sim"]["pushes"] = [{"at": 5.0, "torque": 0.02, "duration": 0.1}]
    data["telemetry"], data["control"] = yaml.safe_load(cfg.read_text())["telemetry"], {"socket": str(tmp_path / "control.sock")}
    cfg.write_text(yaml.safe_dump(data))
    proc = cli("start", "--config", str(cfg), "--duration", "12")
    assert proc.returncode == 0, proc.stderr
    rows, event = assert_clean_end(tmp_path, proc.stderr)
    assert event["falls"] >= 1 and rows[-2]["state"] == "balancing"
    falls = "once" if event["falls"] == 1 else f"{event['falls']} times"
    assert f"fell {falls} and recovered: balancing again when stopped (the last fall: |beta| = " in proc.stdout
    assert "no latched fault" in proc.stdout and "fault: fall" not in proc.stdout


def test_an_output_that_cannot_be_zeroed_says_so_and_exits_3(tmp_path):
    """stuck_output: the plant keeps the last voltage; the daemon must not claim 0 V anywhere."""
    from rip_daemon.service.logs import last_event

    cfg = write_config(tmp_path, realtime=False, faults=[{"at": 2.0, "kind": "stuck_output"}])
    proc = cli("start", "--config", str(cfg), "--duration", "3")
    assert proc.returncode == 3, proc.stderr
    critical = last_event(proc.stderr, "output unconfirmed")
    assert critical is not None and critical["level"] == "critical"
    rows = telemetry(tmp_path)
    assert rows[-1]["state"] == "stopped" and rows[-1]["u"] == "nan"
    assert proc.stdout.strip().splitlines()[-1].startswith(
        "WARNING: the device did not confirm 0 V at the end: the motor may still be energised")
    assert "output unconfirmed" in stopped_event(proc.stderr)["fault"]


def test_a_telemetry_file_that_cannot_be_finished_still_reports_the_run(tmp_path):
    """RLIMIT_FSIZE makes the telemetry writes fail for real (EFBIG; Python ignores SIGXFSZ):
    the run is still summarised, says what failed, and exits 1 rather than dying."""
    import resource
    import subprocess
    import sys

    from tests.conftest import REPO

    cfg = write_config(tmp_path, realtime=False)

    def small_files() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (64 * 1024, 64 * 1024))

    proc = subprocess.run([sys.executable, "-m", "rip_daemon", "start", "--config", str(cfg), "--duration", "8"],
                          capture_output=True, text=True, timeout=60, cwd=REPO, preexec_fn=small_files)
    assert proc.returncode == 1, proc.stderr
    assert "rip-daemon stopped (duration reached)" in proc.stdout
    assert "\ntelemetry: writing " in proc.stdout and "failed: [Errno 27]" in proc.stdout
    assert "Traceback" not in proc.stderr


def test_a_refused_real_time_setting_is_logged_at_warning(tmp_path):
    """docs/systemd.md sends the operator to `journalctl -p warning` for refused RT settings."""
    import json

    cfg = write_config(tmp_path, loop={"realtime": {"cpu_affinity": [4095]}})   # no such CPU: refused
    proc = cli("start", "--config", str(cfg), "--duration", "0.5")
    assert proc.returncode == 0, proc.stderr
    events = [json.loads(line) for line in proc.stderr.splitlines() if line.startswith("{")]
    rt = [e for e in events if e.get("event") == "realtime"]
    assert len(rt) == 1 and rt[0]["level"] == "warning" and "cpu_affinity" in rt[0]["refused"]
