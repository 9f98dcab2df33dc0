"""The client side of the control socket, used by `rip-daemon stop/status`: one request, one reply.

Standard library only (no structlog, no numpy), so the commands start fast.
"""

from __future__ import annotations

import json
import socket
import time

from rip_daemon.service.control_socket.errors import ClientError, NotRunningError, os_reason
from rip_daemon.service.control_socket.wire import MAX_REPLY_BYTES, MAX_REQUEST_BYTES, JsonObject


def request(path: str, command: JsonObject, timeout_s: float = 2.0) -> JsonObject:
    """Send one command to the daemon on `path` and return its reply (the parsed JSON object).

    Raises NotRunningError when nothing listens there, ClientError for any other failure.
    """
    payload = json.dumps(command, separators=(",", ":")).encode() + b"\n"
    if len(payload) > MAX_REQUEST_BYTES + 1:
        raise ClientError(f"request too long (limit {MAX_REQUEST_BYTES} bytes)")
    deadline = time.monotonic() + timeout_s
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as sock:
        sock.settimeout(timeout_s)
        _connect(sock, path, timeout_s)
        try:
            sock.sendall(payload)
            line = _read_reply(sock, path, deadline, timeout_s)
        except socket.timeout:
            raise ClientError(f"rip-daemon on {path} did not answer within {timeout_s:g} s") from None
        except OSError as exc:
            raise ClientError(f"rip-daemon on {path} closed the connection: {os_reason(exc)}") from None
    return _parse_reply(line, path)


def _connect(sock: socket.socket, path: str, timeout_s: float) -> None:
    """Connect, turning each failure into a one-line ClientError."""
    try:
        sock.connect(path)
    except FileNotFoundError:
        raise NotRunningError(f"no rip-daemon is running: {path} does not exist") from None
    except ConnectionRefusedError:
        raise NotRunningError(f"no rip-daemon is listening on {path}") from None
    except PermissionError:
        raise ClientError(f"permission denied on {path} (is this user in the rip-daemon group?)") from None
    except (socket.timeout, BlockingIOError):
        raise ClientError(f"rip-daemon on {path} did not accept the connection within {timeout_s:g} s") from None
    except OSError as exc:
        raise ClientError(f"cannot connect to {path}: {os_reason(exc)}") from None


def _read_reply(sock: socket.socket, path: str, deadline: float, timeout_s: float) -> bytes:
    """Read up to the first newline, within the deadline and MAX_REPLY_BYTES."""
    buf = bytearray()
    while b"\n" not in buf:
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            raise socket.timeout()
        sock.settimeout(remaining)
        chunk = sock.recv(65536)
        if not chunk:
            raise ClientError(f"rip-daemon on {path} closed the connection without a reply")
        buf += chunk
        if len(buf) > MAX_REPLY_BYTES:
            raise ClientError(f"rip-daemon on {path} sent a reply longer than {MAX_REPLY_BYTES} bytes")
    return bytes(buf[:buf.index(b"\n")])


def _parse_reply(line: bytes, path: str) -> JsonObject:
    """The reply object, or a ClientError when it is not one."""
    try:
        reply = json.loads(line)
    except (ValueError, RecursionError):
        raise ClientError(f"rip-daemon on {path} sent a malformed reply") from None
    if not isinstance(reply, dict):
        raise ClientError(f"rip-daemon on {path} sent a reply that is not a JSON object")
    return reply
