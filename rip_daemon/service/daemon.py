"""`start`: the daemon in the foreground, as systemd runs it.

Order matters for safety: the control socket is claimed before the driver is touched (a second
`start` must not even open the device), the driver is opened at 0 V, the loop runs, and every
way out (stop, signal, --duration, fault, exception) ends with 0 V written, telemetry flushed
and the socket removed.
"""

from __future__ import annotations

import signal
import sys
from dataclasses import dataclass
from typing import Any, Optional

from rip_daemon.config import Config
from rip_daemon.errors import EXIT_FAILURE, EXIT_OK, UsageError
from rip_daemon.jsonable import plain
from rip_daemon.run.clock import MonotonicClock, VirtualClock
from rip_daemon.run.loop import ControlLoop
from rip_daemon.run.design_process import design_in_child
from rip_daemon.run.session import Session, build_session

from rip_daemon.service.control_socket import ControlServer, ControlSocketError
from rip_daemon.service.console import ConsoleEvents
from rip_daemon.service.live import LiveTelemetry
from rip_daemon.service.log_queue import LogQueue
from rip_daemon.service.logs import Throttle, get_logger
from rip_daemon.service.realtime import RealtimeState, apply_realtime
from rip_daemon.service.sd_notify import Notifier


# While the loop runs: how long a helper thread (log writer, plan worker) may keep the
# interpreter once a tick wants it (sys.setswitchinterval; Python's default, 5 ms, is a period)
LOOP_SWITCH_INTERVAL_S = 100e-6


class ControlSocketInUse(RuntimeError):
    """The control socket cannot be claimed (another daemon runs there, or the path is wrong)."""


def status_of(loop: ControlLoop, live: Optional[LiveTelemetry] = None,
              logs: Optional[LogQueue] = None) -> dict[str, Any]:
    """The `status --json` object (the fields docs/design.md lists)."""
    sup = loop.supervisor
    return plain({
        "logging": {"dropped": logs.dropped if logs is not None else 0,
                    "queued": logs.queued if logs is not None else 0},
        "state": sup.state,
        "t": loop.t,
        "alpha": loop.alpha,
        "beta": loop.beta,
        "u": loop.u,
        "r": loop.r,
        "target": loop.target,
        "fault": sup.fault_reason,
        "fault_kind": sup.latest.kind.key if sup.latest is not None else None,
        "fault_latched": sup.latched,
        "falls": sup.falls,
        "missed_readings": sup.missed_readings,
        "stuck_arm_probes": sup.stuck_arm_probes,
        "protections": list(loop.driver.protections),
        "limits": {"voltage": sup.limits.voltage, "pendulum_angle": sup.limits.pendulum_angle,
                   "arm_angle": sup.limits.arm_angle},
        "telemetry": {"path": str(loop.telemetry.path) if loop.telemetry is not None else None,
                      "dropped": live.dropped if live is not None else 0,
                      "live": live.endpoints if live is not None else [],
                      "live_failed": live.failed if live is not None else None},
        "timing": {
            "rate_hz": 1.0 / loop.period_s,
            "ticks": loop.ticks,
            "overruns": loop.overruns,
            "latency_us_p50": loop.latency.percentile(50),
            "latency_us_p99": loop.latency.percentile(99),
            "latency_us_max": round(loop.latency.max, 1),  # us; the percentiles are whole-us bucket edges
            "compute_us_p99": loop.compute.percentile(99),
        },
    })


def move_reply(loop: ControlLoop, angle: float, log: Any, live: Optional[LiveTelemetry] = None) -> Any:
    """Carry out a `move` request: the reply (a refusal is an error reply), or, while its plan is
    made off the tick, a callable the control socket asks on later ticks (None until decided)."""
    request = loop.ask_move(angle)
    if request.outcome is not None:
        return _move_said(loop, angle, request.outcome, log, live)
    return lambda: _move_said(loop, angle, request.outcome, log, live) if request.poll(loop) is not None else None


def _move_said(loop: ControlLoop, angle: float, outcome: Any, log: Any,
               live: Optional[LiveTelemetry]) -> dict[str, Any]:
    """The reply to a decided move, logged (and told to the live viewers)."""
    refusal, starts_in, duration = outcome
    if refusal is not None:
        log.info("move refused", angle=angle, reason=refusal)
        return {"ok": False, "error": refusal}
    log.info("move", angle=angle, starts_in_s=round(starts_in, 3), duration_s=round(duration, 3), target=loop.target)
    if live is not None:
        live.event(loop.t, "move", f"move to {angle:+.4f} rad: starts in {starts_in:.2f} s, takes {duration:.2f} s")
    return {"ok": True, "angle": angle, "starts_in_s": starts_in, "duration_s": duration,
            "shaped": loop.reference.shaped}


@dataclass
class StartResult:
    exit_code: int
    stop_reason: str
    status: dict[str, Any]
    telemetry_rows: Optional[int]
    telemetry_error: Optional[str] = None  # the telemetry file could not be finished (exit 1)
    final_u_confirmed: bool = True     # False: the device never confirmed the final 0 V
    state_before_stop: Optional[str] = None   # what the run was doing when it was stopped
    close_error: Optional[str] = None  # what went wrong closing the driver (a driver fault, exit 3)


def run_daemon(config: Config, *, duration: Optional[float] = None,
               socket_path: Optional[str] = None) -> StartResult:
    """Run until stopped; raises DriverOpenError (exit 3) before energising anything on a bad device.

    Every log line of the run, the loop's included, goes through a bounded queue to a writer
    thread (service/log_queue.py): none can block a tick; what a full queue drops is counted
    (status `logging.dropped`, the summary), and everything queued is written before this returns.
    """
    lockstep = config.driver.kind == "sim" and not config.driver.settings.realtime
    if lockstep and duration is None:
        raise UsageError("start: driver.sim.realtime is false, so the loop runs on a virtual clock as fast as the "
                         "CPU allows and would never end; give --duration S, or set driver.sim.realtime: true")
    # before any thread starts (a one-thread process forks its design child): scipy stays out of
    # this process, where it would be resident and, under mlockall, locked
    design = design_in_child(config)
    logs = LogQueue().install()
    try:
        return _run_daemon(config, duration, socket_path, logs, design)
    finally:
        logs.close()


def _run_daemon(config: Config, duration: Optional[float], socket_path: Optional[str],
                logs: LogQueue, design: Any) -> StartResult:
    log = get_logger()
    sim = config.driver.kind == "sim"
    lockstep = sim and not config.driver.settings.realtime
    clock = VirtualClock() if lockstep else MonotonicClock(spin_s=config.loop.realtime.spin_us * 1e-6)
    overrun_log = Throttle(1.0)

    live = LiveTelemetry(config.telemetry.live) if config.telemetry.live is not None else None
    # state changes and faults happen inside the supervisor's checks, before the tick's write:
    # they are said by this service after it, so no log line stands between a fault and 0 V
    console = ConsoleEvents(log, hints=sys.stderr.isatty(), live=live, driver_kind=config.driver.kind)

    def on_overrun(t: float, missed: int) -> None:
        if overrun_log.ready(t):
            log.warning("overrun", t=round(t, 3), missed_periods=missed, suppressed=overrun_log.suppressed)
            overrun_log.suppressed = 0

    notifier = Notifier.from_environment()
    server = ControlServer(socket_path or config.control.socket, status=lambda: status_of(session.loop, live, logs),
                           stop=lambda why: session.loop.request_stop(why),
                           move=lambda angle: move_reply(session.loop, angle, log, live))
    try:
        server.open()  # before the driver: a second daemon never touches the device
    except ControlSocketError as exc:
        raise ControlSocketInUse(str(exc)) from None
    try:
        if live is not None:
            live.start()  # likewise: a port that is taken ends the start before the device opens
        services = [console, server, notifier] + ([live] if live is not None else [])
        session = build_session(config, clock, telemetry_path=config.telemetry.path,
                                services=services, on_state_change=console.on_state_change,
                                on_fault=console.on_fault,
                                on_overrun=on_overrun, design=design)
    except BaseException:
        server.close()  # nothing ran: leave no socket behind
        if live is not None:
            live.close()
        raise
    loop = session.loop
    rt: Optional[RealtimeState] = None

    def on_open(opened: Session) -> None:
        """The driver is open at 0 V: say what it found (quickly: a device watchdog may be armed)."""
        for message in getattr(opened.driver, "messages", ()):
            log.info("driver", message=message)
        for message in getattr(opened.driver, "warnings", ()):
            log.warning("driver", message=message)
        log.info("started", driver=config.driver.kind, clock="virtual" if lockstep else "monotonic", sleep=clock.sleep,
                 rate_hz=config.loop.rate_hz, K=plain(design.K.ravel()), L=plain(design.L),
                 L_d=plain(design.observer_in_use()[0]),
                 observer=design.discretisation if design.disturbance is None else "with disturbance",
                 limits=dict(voltage=config.limits.voltage, pendulum_angle=config.limits.pendulum_angle,
                             arm_angle=config.limits.arm_angle, engage_angle=config.limits.engage_angle),
                 telemetry=config.telemetry.path, socket=server.path,
                 live=live.endpoints if live is not None else None)
        protections = list(opened.driver.protections)
        if protections:
            log.info("protections", armed=protections,
                     meaning="what stops the motor on the device side if this host dies")
        elif not sim:  # a simulation has no motor to protect
            log.warning("protections", armed=[], meaning="nothing on the device side stops the motor if this "
                        "host dies; see docs/hardware.md")
        if rt is not None:  # taken before the open, reported once the run is real; a refusal is worth a look
            (log.warning if rt.refused else log.info)("realtime", applied=rt.applied, refused=rt.refused)

    previous_handlers = {}
    telemetry_error: Optional[str] = None
    switch_interval = sys.getswitchinterval()
    try:
        # a helper thread (log writer, plan worker) holding the interpreter when a tick wakes
        # gives it up within this, not the default 5 ms
        sys.setswitchinterval(LOOP_SWITCH_INTERVAL_S)
        # Signals first: a stop asked for while the device opens ends the run at its first tick.
        for sig in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP):  # no reload: SIGHUP stops at 0 V
            previous_handlers[sig] = signal.signal(sig, lambda s, _f: loop.request_stop(signal.Signals(s).name))
        if not lockstep:  # before the device opens: mlockall can take a while, and an armed device
            rt = apply_realtime(config.loop.realtime)  # watchdog must see its first kick soon after open
        try:
            reason = session.run(duration, on_open=on_open)  # ends at 0 V, driver closed, telemetry finished
        except OSError as exc:  # the telemetry file could not be finished: say so, but report the run
            if loop.ticks == 0:
                raise  # nothing ran (the driver never opened): there is no run to report
            telemetry_error = str(exc)
            reason = loop.stop_reason or "stopped"
            log.error("telemetry", error=telemetry_error)
    finally:
        sys.setswitchinterval(switch_interval)
        notifier.stopping(f"stopping: {loop.stop_reason}")
        for sig, handler in previous_handlers.items():
            signal.signal(sig, handler)
        if rt is not None:
            rt.release()
        server.close()
        console.flush(loop)  # the final tick's state change (and an unconfirmed 0 V) are said now
        if loop.close_error is not None:  # said even when the run itself ended in an exception
            log.error("driver close", driver=config.driver.kind, error=loop.close_error)
        if live is not None:
            live.close()
    status = status_of(loop, live, logs)
    code = loop.supervisor.exit_code or (EXIT_FAILURE if telemetry_error else EXIT_OK)
    log.info("stopped", reason=reason, exit_code=code, fault=loop.supervisor.fault_reason,
             ticks=loop.ticks, overruns=loop.overruns, falls=loop.supervisor.falls,
             telemetry_rows=loop.telemetry.rows if loop.telemetry else None,
             latency_us_p99=status["timing"]["latency_us_p99"], close_error=loop.close_error,
             log_dropped=logs.dropped)
    before = loop.state_before_stop
    return StartResult(code, reason, status, loop.telemetry.rows if loop.telemetry else None,
                       telemetry_error, bool(loop.final_u_confirmed), str(before) if before is not None else None,
                       loop.close_error)


def _fault_text(status: dict[str, Any], before: Optional[str]) -> str:
    """The run's faults in words: a latched one, falls and whether the run had recovered from them
    (balancing again) when it stopped, or none. Only falls clear by themselves."""
    falls, reason = status["falls"], status["fault"]
    if status["fault_latched"]:
        return f"falls {falls}; fault (latched, the motor was held at 0 V): {reason}"
    if falls:
        times = "once" if falls == 1 else f"{falls} times"
        reason = reason.removeprefix("fall: ") if reason else reason
        if before == "balancing":
            return f"fell {times} and recovered: balancing again when stopped (the last fall: {reason}); no latched fault"
        return f"fell {times}; {before or 'not running'} when stopped (the last fall: {reason}); no latched fault"
    return "falls 0; fault: none"


def summary_text(result: StartResult) -> str:
    """What `start` prints when it ends."""
    s, t = result.status, result.status["timing"]
    lines = [
        f"rip-daemon stopped ({result.stop_reason}); final state {s['state']}, exit {result.exit_code}",
        f"ticks {t['ticks']} at {t['rate_hz']:g} Hz, overruns {t['overruns']}, latency p50 {t['latency_us_p50']:.0f} us, "
        f"p99 {t['latency_us_p99']:.0f} us, max {t['latency_us_max']:.0f} us; compute p99 {t['compute_us_p99']:.0f} us",
        _fault_text(s, result.state_before_stop),
    ]
    dropped = s.get("logging", {}).get("dropped", 0)
    if dropped:
        lines.append(f"log lines dropped {dropped} (the log queue was full: the journal or terminal fell behind)")
    if result.telemetry_rows is not None:
        lines.append(f"telemetry rows {result.telemetry_rows} in {s['telemetry']['path']}")
    if result.telemetry_error:
        lines.append(result.telemetry_error)  # "telemetry: writing PATH failed: ..."
    if result.close_error and not (s["fault"] or "").endswith(result.close_error):  # else the fault line says it
        lines.append(f"closing the driver failed: {result.close_error}")
    if not result.final_u_confirmed:
        lines.append("WARNING: the device did not confirm 0 V at the end: the motor may still be energised. "
                     "Switch the amplifier off at the rig, then run `rip-daemon safe-off`.")
    return "\n".join(lines)
