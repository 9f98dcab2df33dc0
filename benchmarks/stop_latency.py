"""Time from a stop request (socket `stop` or SIGTERM) to the daemon's exit, and its last row.

    python benchmarks/stop_latency.py --trials 5

Each trial starts `rip-daemon start` on the real-time sim driver, waits until it balances,
then asks it to stop and measures until the process has exited. Also times the whole
`rip-daemon stop` command (a new Python process) once per trial. Prints JSON.
"""

from __future__ import annotations

import argparse
import csv
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _daemon_run import start_daemon, tmpdir, wait_for, write_config  # noqa: E402


def balancing(sock: Path) -> bool:
    from rip_daemon.service.control_socket import ControlSocketError, request

    try:
        return request(str(sock), {"cmd": "status"}, timeout_s=0.5)["status"]["state"] == "balancing"
    except ControlSocketError:
        return False


def one(how: str) -> dict:
    from rip_daemon.service.control_socket import request

    work = tmpdir("rip-stop-")
    proc = start_daemon(write_config(work), None)
    sock = work / "control.sock"
    if not wait_for(lambda: balancing(sock), 30):
        proc.kill()
        raise RuntimeError("the daemon never balanced")
    time.sleep(0.5)
    t0 = time.monotonic()
    if how == "socket":
        request(str(sock), {"cmd": "stop"})
    elif how == "cli":
        subprocess.run([sys.executable, "-m", "rip_daemon", "stop", "--socket", str(sock)], check=True,
                       capture_output=True)
    else:
        proc.send_signal(signal.SIGTERM)
    proc.communicate(timeout=30)
    elapsed = time.monotonic() - t0
    with open(work / "telemetry.csv", newline="") as f:
        last = list(csv.DictReader(f))[-1]
    return {"how": how, "seconds_to_exit": elapsed, "exit_code": proc.returncode,
            "last_row_state": last["state"], "last_row_u": float(last["u"])}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=3)
    args = ap.parse_args()
    results = [one(how) for _ in range(args.trials) for how in ("socket", "sigterm", "cli")]
    summary = {}
    for how in ("socket", "sigterm", "cli"):
        times = sorted(r["seconds_to_exit"] for r in results if r["how"] == how)
        summary[how] = {"max_s": times[-1], "median_s": times[len(times) // 2],
                        "all_ended_at_0V_stopped": all(r["last_row_u"] == 0.0 and r["last_row_state"] == "stopped"
                                                       and r["exit_code"] == 0 for r in results if r["how"] == how)}
    met = all(summary[h]["max_s"] < 1.0 and summary[h]["all_ended_at_0V_stopped"] for h in ("socket", "sigterm"))
    print(json.dumps({"trials": results, "summary": summary,
                      "target": {"stop_to_exit_under_s": 1.0, "met": met,
                                 "note": "cli includes starting a Python process for `rip-daemon stop`"}},
                     indent=2))


if __name__ == "__main__":
    main()
