"""The control socket: newline-delimited JSON over a UNIX stream socket, served from the loop.

The server owns no thread: the control loop calls `ControlServer.poll(loop)` once per tick and
every poll does bounded, non-blocking work (one poll(2) with a zero timeout when nobody is
connected). Each request is one line holding a JSON object with a "cmd" key; each reply is one
line holding {"ok": true, ...} or {"ok": false, "error": "..."}:

    {"cmd": "status"}  ->  {"ok": true, "status": {...}}
    {"cmd": "stop"}    ->  {"ok": true}            (the loop is asked to stop)
    {"cmd": "move", "angle": 1.5}  ->  {"ok": true, "angle", "starts_in_s", "duration_s", "shaped"}
                                       or {"ok": false, "error": "<why it was refused>"}

Every resource a client can consume is bounded: simultaneous clients, accepts, bytes read and
requests handled per tick, request length, unread reply bytes, and idle time. A client that
exceeds a bound gets an error reply where one can still be sent, and is dropped; the server
keeps serving everyone else. `request()` is the client side, used by `rip-daemon stop/status`.

Modules: `errors` (the exceptions), `wire` (framing, limits, encoding), `server`
(ControlServer), `stale` (the stale-socket probe), `client` (request).
"""

from __future__ import annotations

from rip_daemon.service.control_socket.client import request
from rip_daemon.service.control_socket.errors import (AlreadyRunningError, ClientError,
                                                      ControlSocketError, NotRunningError,
                                                      SocketPathError)
from rip_daemon.service.control_socket.server import DIR_MODE, SOCKET_MODE, ControlServer, ServerLimits
from rip_daemon.service.control_socket.wire import (COMMANDS, MAX_REPLY_BYTES, MAX_REQUEST_BYTES,
                                                    STOP_REASON, JsonObject)

__all__ = [
    "COMMANDS", "DIR_MODE", "MAX_REPLY_BYTES", "MAX_REQUEST_BYTES", "SOCKET_MODE", "STOP_REASON",
    "AlreadyRunningError", "ClientError", "ControlServer", "ControlSocketError", "JsonObject",
    "NotRunningError", "ServerLimits", "SocketPathError", "request",
]
