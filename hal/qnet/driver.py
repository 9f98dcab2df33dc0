"""The NI ELVIS II + QNET 2.0 rotary pendulum through the real `nidaqmx` package.

Four NI-DAQmx tasks, created and started once at open: one angular-encoder counter task per
encoder (a task holds one counter input channel; X4 decoding, radians, pulses_per_rev = encoder
lines), one AO voltage task for the amplifier's command, and an optional DO task for the
amplifier's enable line. Every tick reads both counters and writes the AO on demand
(software-timed): the USB ELVIS II has no hardware-timed single point, and on-demand I/O keeps
the loop's own absolute deadlines in charge. With `grpc` set, the same tasks live on NI's gRPC
Device Server on another host (nidaqmx's GrpcSessionOptions), so no NI runtime is needed here.

Errors: a missing NI-DAQmx runtime, an unknown device, a wrong channel name or an unreachable
server raise DriverOpenError with one sentence; any DAQmx or gRPC error while running raises
DriverIOError (the loop then faults and the base writes 0 V).
"""

from __future__ import annotations

import logging
import math
from contextlib import contextmanager
from typing import Any, Iterator, Optional

from hal.base import Driver, DriverContext, wrap_angle
from hal.errors import DriverConfigError, DriverIOError, DriverOpenError, first_line
from hal.qnet.config import QnetConfig

try:  # the registry imports this module only for kind "qnet"; a missing package is an open error
    import nidaqmx
    import nidaqmx.system
    from nidaqmx.constants import AngleUnits, EncoderType, LineGrouping, VoltageUnits
    from nidaqmx.errors import (DaqError, DaqNotFoundError, DaqNotSupportedError,
                                Error as NidaqmxError, RpcError)
    from nidaqmx.grpc_session_options import GrpcSessionOptions, SessionInitializationBehavior
    from nidaqmx.stream_readers import CounterReader
    from nidaqmx.stream_writers import AnalogSingleChannelWriter, DigitalSingleChannelWriter
    _IMPORT_ERROR: Optional[ImportError] = None
except ImportError as exc:  # pragma: no cover - nidaqmx is a dependency of the project
    nidaqmx = None  # type: ignore[assignment]
    _IMPORT_ERROR = exc

log = logging.getLogger("hal.qnet")

_NO_RUNTIME = ("the NI-DAQmx runtime is not installed on this machine (nidaqmx found no NI-DAQmx "
               "driver); install NI-DAQmx, or set driver.qnet.grpc to reach an NI gRPC Device Server "
               "on the host the ELVIS II is plugged into")
_ROLES = ("arm", "pendulum", "motor", "enable")


class QnetDriver(Driver):
    """Two encoder counters and one AO (plus an optional enable line) on an NI DAQ device."""

    kind = "qnet"

    def __init__(self, config: QnetConfig, context: DriverContext) -> None:
        super().__init__(context)
        _check_config(config)
        self._config = config
        lo, hi = config.output_range
        self._ao_min, self._ao_max = float(lo), float(hi)
        self._gain = float(config.amplifier_gain)
        self._down = config.pendulum_zero == "down"
        self._arm_sign = float(config.arm_sign)
        self._pendulum_sign = float(config.pendulum_sign)
        self._io_timeout = max(context.period_s, 1e-3)  # DAQmx timeout: on-demand I/O never waits
        prefix = config.grpc.session if config.grpc is not None else "rip-daemon"
        self._task_names = {role: f"{prefix}-{role}" for role in _ROLES}
        self._tasks: dict[str, Any] = {}
        self._arm_reader: Any = None
        self._pendulum_reader: Any = None
        self._ao_writer: Any = None
        self._enable_writer: Any = None
        self._enabled = False
        self._disable_failed = False
        self._raw_channel: Any = None
        self._interceptor: Any = None
        self._grpc_channel: Any = None
        self._link_lost = False
        self.last_ao_volts = 0.0   # the last AO value the device accepted (motor volts / gain)
        limit_ao = context.voltage_limit / self._gain
        if limit_ao > self._ao_max or -limit_ao < self._ao_min:
            log.warning("limits.voltage %.3g V needs %.3g V on the AO at amplifier_gain %.3g, beyond "
                        "driver.qnet.output_range %s: the AO clips first", context.voltage_limit,
                        limit_ao, self._gain, config.output_range)

    # ----- driver hooks ----------------------------------------------------------------
    def _open(self) -> None:
        """Create, check and start the tasks (AO at 0 V, then enable high); on failure leave nothing."""
        if nidaqmx is None:
            raise DriverOpenError(f"qnet driver: the nidaqmx Python package is not installed ({_IMPORT_ERROR}); "
                                  "pip install nidaqmx")
        try:
            self._open_tasks()
        except BaseException:
            self._release()
            raise

    def _read(self) -> tuple[float, float]:
        """Two on-demand counter reads -> (alpha, beta from upright wrapped to (-pi, pi])."""
        try:
            raw_arm = self._arm_reader.read_one_sample_double(timeout=self._io_timeout)
            raw_pendulum = self._pendulum_reader.read_one_sample_double(timeout=self._io_timeout)
        except NidaqmxError as exc:
            raise self._io_error("reading the encoders", exc) from None
        alpha = self._arm_sign * raw_arm
        beta = self._pendulum_sign * raw_pendulum
        return (alpha, wrap_angle(beta - math.pi if self._down else beta))

    def _write(self, volts: float) -> None:
        """One on-demand AO write of volts / amplifier_gain, clipped to output_range."""
        ao = volts / self._gain
        ao = self._ao_max if ao > self._ao_max else self._ao_min if ao < self._ao_min else ao
        if ao != 0.0 and self._enable_writer is not None and not self._enabled:
            raise DriverIOError("qnet driver: the amplifier enable line was dropped after a failed 0 V "
                                "write; close and reopen the driver")
        try:
            self._ao_writer.write_one_sample(ao, timeout=self._io_timeout)
        except NidaqmxError as exc:
            if ao == 0.0:
                self._disable_amplifier()  # the AO did not take 0 V: cut the amplifier the other way
            raise self._io_error("writing the motor voltage", exc) from None
        self.last_ao_volts = ao

    def _close(self) -> None:
        """Enable line low, every task cleared, the channel closed; raises once with all that failed."""
        problems = []
        if self._interceptor is not None:  # a link that already failed gets short deadlines: no hang
            grpc_cfg = self._config.grpc
            self._interceptor.timeout_s = grpc_cfg.io_timeout_s if self._link_lost else grpc_cfg.open_timeout_s
        if not self._disable_amplifier():
            problems.append("the enable line could not be driven low")
        problems += self._release()
        if problems:
            raise DriverIOError("qnet driver: closing: " + "; ".join(problems))

    # ----- open ------------------------------------------------------------------------
    def _open_tasks(self) -> None:
        """The open sequence: devices, channel checks, stale sessions, tasks, starts, 0 V, enable."""
        cfg = self._config
        sessions = self._connect() if cfg.grpc is not None else None
        plain = sessions.plain() if sessions is not None else None  # Device and System: no session
        with self._open_errors("list the NI-DAQmx devices"):
            devices = list(nidaqmx.system.System(grpc_options=plain).devices.device_names)
        if cfg.device not in devices:
            found = ", ".join(devices) if devices else "none (is the ELVIS II powered and connected?)"
            raise DriverOpenError(f"qnet driver: NI-DAQmx device {cfg.device!r} not found {self._where()}; devices "
                                  f"found: {found}; set driver.qnet.device to one of them")
        with self._open_errors(f"query device {cfg.device}"):
            device = nidaqmx.system.Device(cfg.device, grpc_options=plain)
            counters = list(device.ci_physical_chans.channel_names)
            outputs = list(device.ao_physical_chans.channel_names)
            lines = list(device.do_lines.channel_names) if cfg.enable_line else []
            product = device.product_type
        arm = self._check_channel("arm_counter", cfg.arm_counter, counters, "counter input")
        pendulum = self._check_channel("pendulum_counter", cfg.pendulum_counter, counters, "counter input")
        motor = self._check_channel("motor_output", cfg.motor_output, outputs, "analog output")
        enable = (self._check_channel("enable_line", cfg.enable_line, lines, "digital output line")
                  if cfg.enable_line else None)
        log.info("qnet: %s %r %s: arm %s, pendulum %s, motor %s, enable %s", product, cfg.device,
                 self._where(), arm, pendulum, motor, enable or "none")
        if sessions is not None:
            self._clear_stale_tasks(sessions)
        with self._open_errors("create the encoder tasks"):
            for role, channel in (("arm", arm), ("pendulum", pendulum)):
                task = self._new_task(role, sessions)
                task.ci_channels.add_ci_ang_encoder_chan(
                    channel, name_to_assign_to_channel=role, decoding_type=EncoderType.X_4,
                    zidx_enable=False, units=AngleUnits.RADIANS, pulses_per_rev=cfg.encoder_lines,
                    initial_angle=0.0)
        with self._open_errors("create the motor output task"):
            task = self._new_task("motor", sessions)
            task.ao_channels.add_ao_voltage_chan(motor, name_to_assign_to_channel="motor",
                                                 min_val=self._ao_min, max_val=self._ao_max,
                                                 units=VoltageUnits.VOLTS)
        if enable is not None:
            with self._open_errors("create the enable-line task"):
                task = self._new_task("enable", sessions)
                task.do_channels.add_do_chan(enable, name_to_assign_to_lines="enable",
                                             line_grouping=LineGrouping.CHAN_PER_LINE)
        with self._open_errors("start the encoder tasks (this zeroes both encoders)"):
            for role in ("arm", "pendulum"):
                self._tasks[role].start()
            self._arm_reader = CounterReader(self._tasks["arm"].in_stream)
            self._pendulum_reader = CounterReader(self._tasks["pendulum"].in_stream)
        with self._open_errors("start the motor output at 0 V"):
            self._tasks["motor"].start()
            self._ao_writer = AnalogSingleChannelWriter(self._tasks["motor"].out_stream, auto_start=False)
            self._ao_writer.write_one_sample(0.0, timeout=self._io_timeout)
            self.last_ao_volts = 0.0
        if enable is not None:
            with self._open_errors("drive the amplifier enable line high"):
                self._tasks["enable"].start()
                self._enable_writer = DigitalSingleChannelWriter(self._tasks["enable"].out_stream,
                                                                 auto_start=False)
                self._enable_writer.write_one_sample_one_line(True, timeout=self._io_timeout)
                self._enabled = True
        if self._interceptor is not None:
            self._interceptor.timeout_s = cfg.grpc.io_timeout_s  # from now on: per-tick deadlines

    def _connect(self) -> "_Sessions":
        """Open the gRPC channel to the server; returns the maker of session options on it."""
        grpc_cfg = self._config.grpc
        try:
            from hal.qnet import _grpc
        except ImportError as exc:
            raise DriverOpenError(f"qnet driver: driver.qnet.grpc needs grpcio, which is not installed "
                                  f"({exc}); pip install 'nidaqmx[grpc]'") from None
        try:
            self._raw_channel, self._grpc_channel, self._interceptor = _grpc.open_channel(
                grpc_cfg.address, grpc_cfg.open_timeout_s)
        except TimeoutError:
            raise DriverOpenError(f"qnet driver: cannot reach the NI gRPC Device Server at {grpc_cfg.address} within "
                                  f"{grpc_cfg.open_timeout_s:g} s (driver.qnet.grpc.address); is it "
                                  f"running and is the port open?") from None
        return _Sessions(self._grpc_channel)

    def _new_task(self, role: str, sessions: Optional["_Sessions"]) -> Any:
        """Create one task named after its role (on a server: a new session of that name)."""
        name = self._task_names[role]
        if sessions is None:
            task = nidaqmx.Task(name)
        else:
            task = nidaqmx.Task(name, grpc_options=sessions.initialize(name))
        self._tasks[role] = task
        return task

    def _clear_stale_tasks(self, sessions: "_Sessions") -> None:
        """Clear sessions of our names left on the server by a run that died without closing.

        A killed daemon leaves its tasks on the server, holding the channels and, for the AO, the
        last voltage; `safe-off` after a crash must still work, so the AO is set to 0 V before the
        stale task is cleared (a cleared AO task keeps its last value on the pin).
        """
        for role in _ROLES:
            name = self._task_names[role]
            try:
                stale = nidaqmx.Task(name, grpc_options=sessions.attach(name))
            except NidaqmxError:
                continue  # no such session: the usual case
            log.warning("qnet: clearing task %r left on the NI gRPC Device Server by an earlier run", name)
            try:
                if role == "motor":
                    AnalogSingleChannelWriter(stale.out_stream, auto_start=True).write_one_sample(
                        0.0, timeout=self._io_timeout)
                elif role == "enable":
                    DigitalSingleChannelWriter(stale.out_stream, auto_start=True).write_one_sample_one_line(
                        False, timeout=self._io_timeout)
            except NidaqmxError as exc:
                log.warning("qnet: could not zero the stale task %r: %s", name, first_line(exc))
            with self._open_errors(f"clear the stale task {name!r} on the server"):
                stale.close()

    def _check_channel(self, key: str, name: str, valid: list[str], what: str) -> str:
        """The fully qualified physical channel for config `key`, or DriverOpenError listing valid ones."""
        dev = self._config.device
        full = name if name.startswith(dev + "/") else f"{dev}/{name}"
        if full not in valid:
            short = [v[len(dev) + 1:] if v.startswith(dev + "/") else v for v in valid]
            listed = ", ".join(short) if short else "none"
            raise DriverOpenError(f"qnet driver: driver.qnet.{key}: {name!r} is not a {what} of {dev} "
                                  f"(valid: {listed})")
        return full

    def _where(self) -> str:
        """Where the DAQ is, for messages."""
        grpc_cfg = self._config.grpc
        return f"on the NI gRPC Device Server at {grpc_cfg.address}" if grpc_cfg else "on this machine"

    @contextmanager
    def _open_errors(self, doing: str) -> Iterator[None]:
        """Turn what nidaqmx raises while opening into DriverOpenError with one sentence."""
        try:
            yield
        except DriverOpenError:
            raise
        except DaqNotFoundError:
            raise DriverOpenError(f"qnet driver: {_NO_RUNTIME}") from None
        except DaqNotSupportedError as exc:
            raise DriverOpenError(f"qnet driver: NI-DAQmx does not support this platform ({first_line(exc)}); "
                                  "set driver.qnet.grpc to use a DAQ host that it does support") from None
        except ImportError as exc:
            raise DriverOpenError(f"qnet driver: nidaqmx's gRPC support is not installed ({exc}); "
                                  "pip install 'nidaqmx[grpc]'") from None
        except RpcError as exc:
            raise DriverOpenError(f"qnet driver: could not {doing}: the NI gRPC Device Server at "
                                  f"{self._config.grpc.address} answered {exc.rpc_code.name}: "
                                  f"{first_line(exc.description)}") from None
        except DaqError as exc:
            raise DriverOpenError(f"qnet driver: could not {doing} {self._where()}: DAQmx error "
                                  f"{exc.error_code}: {first_line(exc)}") from None
        except NidaqmxError as exc:
            raise DriverOpenError(f"qnet driver: could not {doing}: {first_line(exc)}") from None

    # ----- running and closing ---------------------------------------------------------
    def _io_error(self, doing: str, exc: BaseException) -> DriverIOError:
        """One-line DriverIOError for a DAQmx or gRPC failure while running."""
        if isinstance(exc, RpcError):
            from hal.qnet._grpc import LINK_LOST_CODES
            self._link_lost = self._link_lost or exc.rpc_code in LINK_LOST_CODES
            return DriverIOError(f"qnet driver: {doing} failed: the NI gRPC Device Server at "
                                 f"{self._config.grpc.address} answered {exc.rpc_code.name} "
                                 f"({first_line(exc.description)})")
        if isinstance(exc, DaqError):
            return DriverIOError(f"qnet driver: {doing} failed: DAQmx error {exc.error_code}: "
                                 f"{first_line(exc)}")
        return DriverIOError(f"qnet driver: {doing} failed: {first_line(exc)}")

    def _disable_amplifier(self) -> bool:
        """Drive the enable line low (best effort); True when there is none or it took."""
        if self._enable_writer is None:
            return True
        try:
            self._enable_writer.write_one_sample_one_line(False, timeout=self._io_timeout)
        except NidaqmxError as exc:
            if not self._disable_failed:  # the loop retries every tick: say it once
                log.warning("qnet: could not drive the enable line low: %s", first_line(exc))
            self._disable_failed = True
            return False
        self._enabled = False
        return True

    def _release(self) -> list[str]:
        """Clear every task and close the gRPC channel; never raises, returns what went wrong."""
        problems = []
        for role in reversed(_ROLES):
            task = self._tasks.pop(role, None)
            if task is None:
                continue
            try:
                task.close()
            except NidaqmxError as exc:
                problems.append(f"task {self._task_names[role]!r} not cleared ({first_line(exc)})")
        self._arm_reader = self._pendulum_reader = self._ao_writer = self._enable_writer = None
        self._enabled = self._disable_failed = False
        if self._raw_channel is not None:
            self._raw_channel.close()
        self._raw_channel = self._grpc_channel = self._interceptor = None
        self._link_lost = False
        return problems


class _Sessions:
    """nidaqmx GrpcSessionOptions on one channel: a task's session name must equal its task name."""

    def __init__(self, channel: Any) -> None:
        self._channel = channel

    def plain(self) -> Any:
        """Options for System and Device queries, which open no session."""
        return GrpcSessionOptions(self._channel, "")

    def initialize(self, name: str) -> Any:
        """Options that require a new session `name` on the server."""
        return GrpcSessionOptions(self._channel, name,
                                  initialization_behavior=SessionInitializationBehavior.INITIALIZE_SERVER_SESSION)

    def attach(self, name: str) -> Any:
        """Options that only attach to an existing session `name`."""
        return GrpcSessionOptions(self._channel, name,
                                  initialization_behavior=SessionInitializationBehavior.ATTACH_TO_SERVER_SESSION)


def _check_config(cfg: QnetConfig) -> None:
    """Reject settings the device could never honour, naming the key (exit 2, not 3)."""
    lo, hi = cfg.output_range
    if not lo < hi:
        raise DriverConfigError("driver.qnet.output_range", f"min {lo:g} must be below max {hi:g}")
    if not lo <= 0.0 <= hi:
        raise DriverConfigError("driver.qnet.output_range", "must include 0 V, the safe output")
    for key in ("device", "arm_counter", "pendulum_counter", "motor_output"):
        value = getattr(cfg, key)
        if not value or value != value.strip():
            raise DriverConfigError(f"driver.qnet.{key}", f"expected a channel name, got {value!r}")
    if cfg.arm_counter == cfg.pendulum_counter:
        raise DriverConfigError("driver.qnet.pendulum_counter",
                                f"the same counter as driver.qnet.arm_counter ({cfg.arm_counter!r})")
    if cfg.grpc is not None:
        address = cfg.grpc.address
        host, sep, port = address.rpartition(":")
        if not sep or not host or not port.isdigit():
            raise DriverConfigError("driver.qnet.grpc.address", f"expected host:port, got {address!r}")
        if not cfg.grpc.session or "/" in cfg.grpc.session:
            raise DriverConfigError("driver.qnet.grpc.session", "expected a name without '/'")
