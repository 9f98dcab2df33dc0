"""structlog set-up: JSON lines for journald when stderr is not a terminal, readable text on a TTY."""

from __future__ import annotations

import json
import logging
import sys
from typing import Any, Optional

import structlog


def configure_logging(level: int = logging.INFO, json_lines: bool | None = None) -> None:
    """Route structlog to stderr; JSON unless stderr is a terminal (or as `json_lines` says)."""
    if json_lines is None:
        json_lines = not sys.stderr.isatty()
    if json_lines:  # the journal's: full precision, UTC ISO times, as before
        processors = [structlog.processors.add_log_level, structlog.processors.TimeStamper(fmt="iso", utc=True),
                      structlog.processors.JSONRenderer()]
    else:  # a person's: local time of day, numbers rounded
        processors = [structlog.processors.add_log_level, structlog.processors.TimeStamper(fmt="%H:%M:%S", utc=False),
                      round_numbers, structlog.dev.ConsoleRenderer(colors=False)]
    structlog.configure(
        processors=processors,
        wrapper_class=structlog.make_filtering_bound_logger(level),
        logger_factory=structlog.PrintLoggerFactory(file=sys.stderr),
        cache_logger_on_first_use=False,
    )


def _rounded(value: Any) -> Any:
    if isinstance(value, float):
        return float(f"{value:.4g}")
    if isinstance(value, (list, tuple)):
        return type(value)(_rounded(v) for v in value)
    if isinstance(value, dict):
        return {k: _rounded(v) for k, v in value.items()}
    return value


def round_numbers(_logger: Any, _name: str, event: dict[str, Any]) -> dict[str, Any]:
    """structlog processor: floats to 4 significant digits, for a person reading a terminal."""
    return {k: _rounded(v) for k, v in event.items()}


def get_logger(name: str = "rip-daemon") -> structlog.typing.FilteringBoundLogger:
    return structlog.get_logger(name)


class Throttle:
    """Lets an event through at most once per `interval_s` of the given time base, counting the rest."""

    def __init__(self, interval_s: float) -> None:
        self.interval_s = interval_s
        self._last = -float("inf")
        self.suppressed = 0

    def ready(self, now: float) -> bool:
        if now - self._last >= self.interval_s:
            self._last = now
            return True
        self.suppressed += 1
        return False


def last_event(log_text: str, event: str) -> Optional[dict[str, Any]]:
    """The last JSON log line of `event` in a daemon's captured stderr (tests, benchmarks)."""
    for line in reversed(log_text.splitlines()):
        try:
            record = json.loads(line)
        except ValueError:
            continue
        if isinstance(record, dict) and record.get("event") == event:
            return record
    return None
