"""The control socket's errors, each with a one-line message fit for stderr.

Kept apart from the server so that the client (`rip-daemon stop/status`) can raise them cheaply.
"""

from __future__ import annotations


class ControlSocketError(Exception):
    """Base of every error raised here; its message is one line fit for stderr."""


class AlreadyRunningError(ControlSocketError):
    """A live daemon already listens on the socket path, so this one must not start."""


class SocketPathError(ControlSocketError):
    """The socket path cannot be used (not a socket, no permission, too long, ...)."""


class ClientError(ControlSocketError, ConnectionError):
    """A request could not be completed: no answer, a broken reply, no permission."""


class NotRunningError(ClientError):
    """No daemon listens on the socket path (missing file, or a stale one from a crash)."""


def os_reason(exc: OSError) -> str:
    """The human part of an OSError ("Permission denied"), for the messages above."""
    return exc.strerror or str(exc)
