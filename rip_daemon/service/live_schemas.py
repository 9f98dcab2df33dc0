"""What a live or recorded /rip/state and /rip/events message holds (JSON Schema), shared by the
live publisher and the MCAP recording."""

from __future__ import annotations

STATE_FIELDS = ("t", "r", "alpha", "beta", "alpha_dot_hat", "beta_dot_hat", "u", "state", "latency_us",
                "compute_us", "alpha_true", "beta_true", "alpha_dot_true", "beta_dot_true")
NUMBER_FIELDS = tuple(f for f in STATE_FIELDS if f != "state")
_NUMBER = {"type": ["number", "null"]}
STATE_SCHEMA = {
    "title": "rip.State", "type": "object",
    "properties": {**{k: _NUMBER for k in NUMBER_FIELDS}, "state": {"type": "string"},
                   "timestamp": {"type": "number", "description": "the tick's wall-clock time, s since the epoch"}},
}
EVENT_SCHEMA = {
    "title": "rip.Event", "type": "object",
    "properties": {"t": {"type": "number"}, "kind": {"type": "string"}, "text": {"type": "string"},
                   "timestamp": {"type": "number"}},
}
