"""The stale-socket probe: before binding, tell a crashed daemon's socket file from a live one.

A socket file nobody listens on is removed; a live daemon or a file that is not a socket is refused.
"""

from __future__ import annotations

import os
import socket
import stat

import structlog

from rip_daemon.service.control_socket.errors import AlreadyRunningError, SocketPathError, os_reason

_log = structlog.get_logger(__name__)


def remove_stale_socket(path: str) -> None:
    """Unlink `path` if it is a socket nobody listens on; refuse a live or foreign file."""
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return
    except OSError as exc:
        raise SocketPathError(f"cannot check the control socket {path}: {os_reason(exc)}") from None
    if not stat.S_ISSOCK(st.st_mode):
        raise SocketPathError(f"{path} exists and is not a socket; not replacing it "
                              f"(remove it or choose another control.socket path)")
    probe = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    probe.settimeout(1.0)
    try:
        probe.connect(path)
    except ConnectionRefusedError:
        pass  # stale: the process that bound it is gone
    except FileNotFoundError:
        return
    except (BlockingIOError, socket.timeout):
        raise AlreadyRunningError(already_running_text(path)) from None  # alive, backlog full
    except OSError as exc:
        raise SocketPathError(f"cannot check the control socket {path}: {os_reason(exc)}") from None
    else:
        raise AlreadyRunningError(already_running_text(path))
    finally:
        probe.close()
    try:
        os.unlink(path)
    except FileNotFoundError:
        pass
    _log.info("replaced a stale control socket", socket=path)


def already_running_text(path: str) -> str:
    """The message refusing a second daemon on `path`."""
    return f"another rip-daemon is already running on {path}"
