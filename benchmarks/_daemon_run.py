"""Helpers for benchmarks that run the real `rip-daemon start` in a subprocess."""

from __future__ import annotations

import copy
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Optional

import yaml

REPO = Path(__file__).resolve().parents[1]
QUICKSTART = REPO / "config" / "quickstart.yaml"


def write_config(workdir: Path, *, disturbance: Optional[dict] = None, steps: Optional[list] = None,
                 base: Path = QUICKSTART, sim: Optional[dict] = None, loop: Optional[dict] = None) -> Path:
    """A copy of the quick-start config with telemetry and socket in `workdir`."""
    data = yaml.safe_load(base.read_text())
    data = copy.deepcopy(data)
    data["telemetry"] = {"path": str(workdir / "telemetry.csv")}
    data["control"] = {"socket": str(workdir / "control.sock")}
    if disturbance is not None:
        data["driver"]["sim"]["disturbance"] = disturbance
    if steps is not None:
        data["reference"]["steps"] = steps
    data["driver"]["sim"].update(sim or {})
    if loop:
        data.setdefault("loop", {}).update(loop)
    path = workdir / "config.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def start_daemon(config: Path, duration: Optional[float]) -> subprocess.Popen:
    """`rip-daemon start` as systemd would run it (JSON logs on stderr)."""
    cmd = [sys.executable, "-m", "rip_daemon", "start", "--config", str(config)]
    if duration is not None:
        cmd += ["--duration", str(duration)]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO)


def final_log(stderr_text: str) -> dict[str, Any]:
    """The daemon's last `stopped` log event."""
    from rip_daemon.service.logs import last_event

    event = last_event(stderr_text, "stopped")
    if event is None:
        raise RuntimeError(f"no 'stopped' event in the daemon's log:\n{stderr_text[-2000:]}")
    return event


def telemetry_column(path: Path, name: str) -> list[str]:
    import csv

    with open(path, newline="") as f:
        return [row[name] for row in csv.DictReader(f)]


def rss_kib(pid: int) -> Optional[int]:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def percentile(sorted_values: list[float], q: float) -> float:
    if not sorted_values:
        return float("nan")
    k = max(0, min(len(sorted_values) - 1, int(round(q / 100.0 * len(sorted_values) + 0.5)) - 1))
    return sorted_values[k]


def tmpdir(prefix: str) -> Path:
    return Path(tempfile.mkdtemp(prefix=prefix))


def wait_for(predicate, timeout_s: float, poll_s: float = 0.05) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(poll_s)
    return False


__all__ = ["write_config", "start_daemon", "final_log", "telemetry_column", "rss_kib", "percentile",
           "tmpdir", "wait_for", "os"]
