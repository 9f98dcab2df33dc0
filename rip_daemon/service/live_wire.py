"""The records the daemon sends its live publisher down a pipe: a tick is one fixed-size record
(kind byte, state code, the wall-clock time and the numbers of `NUMBER_FIELDS`, NaN for none),
an event a kind byte, a 2-byte length and its JSON. Each is one write of at most PIPE_BUF bytes,
so the kernel never splits it."""

from __future__ import annotations

import json
import struct
from dataclasses import dataclass
from typing import Any

from rip_daemon.safety.faults import State
from rip_daemon.service.live_schemas import NUMBER_FIELDS

STATES = tuple(s.value for s in State)
MAX_EVENT_BYTES = 4000  # under PIPE_BUF (4096) with the header


@dataclass(frozen=True)
class RecordKind:
    kind: bytes
    record: struct.Struct

    @property
    def size(self) -> int:
        return self.record.size


SAMPLE = RecordKind(b"S", struct.Struct(f"<cBd{len(NUMBER_FIELDS)}d"))
EVENT = RecordKind(b"E", struct.Struct("<cH"))
STATE_CODES = {s: i for i, s in enumerate(State)}


def encode_sample(wall: float, state: State, numbers: tuple) -> bytes:
    return SAMPLE.record.pack(SAMPLE.kind, STATE_CODES.get(state, 255), wall, *numbers)


def encode_event(event: dict[str, Any]) -> bytes:
    data = json.dumps(event, separators=(",", ":")).encode()
    if len(data) > MAX_EVENT_BYTES:  # shorten the text, not the JSON: it must still parse
        cut = dict(event, text=event.get("text", "")[:MAX_EVENT_BYTES // 8] + "...")
        data = json.dumps(cut, separators=(",", ":")).encode()
    return EVENT.record.pack(EVENT.kind, len(data)) + data


def decode_event(data: bytes) -> dict[str, Any]:
    try:
        return json.loads(data)
    except ValueError:  # cut at MAX_EVENT_BYTES: keep what can be said
        return {"t": 0.0, "kind": "event", "text": data.decode(errors="replace"), "timestamp": 0.0}
