"""The wire format shared by server and client: one line of strict JSON per request and reply.

Imports only the standard library and `rip_daemon.jsonable`, so the client stays light.
"""

from __future__ import annotations

import json
from typing import Any

from rip_daemon.jsonable import plain

MAX_REQUEST_BYTES = 4096
MAX_REPLY_BYTES = 1 << 20          # what the client accepts before calling the reply broken
STOP_REASON = "stop requested over the control socket"
COMMANDS = ("status", "stop", "move")

JsonObject = dict[str, Any]


def error_reply(message: str) -> JsonObject:
    """The reply that refuses a request: {"ok": false, "error": message}."""
    return {"ok": False, "error": message}


def encode(reply: JsonObject) -> bytes:
    """One reply line: strict JSON (numpy values as numbers, NaN and infinities as null),
    newline-terminated; never raises on such values."""
    return json.dumps(plain(reply), allow_nan=False, separators=(",", ":")).encode() + b"\n"
