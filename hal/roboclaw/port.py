"""Opening the RoboClaw's serial port through pyserial, and naming the ways a port fails.

`open_port` opens exclusively with non-blocking reads (the link keeps its own deadlines) and bounded
writes, and turns pyserial's errors into one sentence (a port that does not exist, permission denied,
busy) as DriverOpenError, or DriverConfigError for a baud rate the port refuses. Imported by the link
only, so importing `hal` never imports pyserial.
"""

from __future__ import annotations

import errno
import termios

import serial

from hal.errors import DriverConfigError, DriverOpenError
from hal.roboclaw.config import RoboclawConfig


def open_port(config: RoboclawConfig, write_timeout_s: float) -> serial.Serial:
    """The port of `config`, opened exclusively; reads never block, writes give up after `write_timeout_s`."""
    try:
        return serial.Serial(config.port, baudrate=config.baudrate, timeout=0,
                             write_timeout=write_timeout_s, exclusive=True)
    except ValueError as exc:
        raise DriverConfigError("driver.roboclaw.baudrate", f"not usable by the serial port ({exc})") from None
    except serial.SerialException as exc:
        raise DriverOpenError(open_error_text(config.port, exc)) from None


def describe(exc: BaseException) -> str:
    """An exception as a short text; termios.error carries (errno, text) like OSError."""
    if isinstance(exc, termios.error) and len(exc.args) == 2:
        return f"[Errno {exc.args[0]}] {exc.args[1]}"
    return str(exc) or type(exc).__name__


def open_error_text(port: str, exc: serial.SerialException) -> str:
    """One sentence for a port that would not open, from pyserial's errno."""
    code = getattr(exc, "errno", None)
    if code in (errno.ENOENT, errno.ENODEV, errno.ENXIO):
        return (f"roboclaw driver: serial port {port} does not exist (is the RoboClaw plugged in and powered? "
                f"see docs/hardware.md for the udev rule).")
    if code in (errno.EACCES, errno.EPERM):
        return (f"roboclaw driver: permission denied on serial port {port} (add the user to the dialout "
                f"group and log in again).")
    if code in (errno.EAGAIN, errno.EWOULDBLOCK, errno.EBUSY):
        return f"roboclaw driver: serial port {port} is busy: another program holds it open exclusively."
    return f"roboclaw driver: cannot open serial port {port} ({exc})."
