"""The project's error tree, rooted here in the lowest layer so that `hal` and `rip_daemon` share it.

Every driver raises only `HalError` subclasses. `SettingError` is the one base of every error
that names a config key (`path`) and says what is wrong with it (`message`); the daemon's
ConfigError and DesignError derive from it too, and the CLI maps all of them to exit 2.
"""

from __future__ import annotations


class SettingError(ValueError):
    """A setting is wrong: `path` is the dotted config key, `message` what is wrong with it."""

    def __init__(self, path: str, message: str) -> None:
        super().__init__(f"{path}: {message}")
        self.path = path
        self.message = message


class HalError(Exception):
    """Base of every error a driver raises."""


class DriverOpenError(HalError):
    """The driver could not be opened (device absent, runtime missing, bad channel)."""


class DriverIOError(HalError):
    """A read or write failed while running (link lost, device error, timeout)."""


class ReadingMissed(DriverIOError):
    """This tick's reading did not arrive, but the link is still up.

    `held` is the last good reading (alpha, beta); whether to use it is the caller's decision
    (the supervisor's, in the daemon). A caller that does not know this error treats it as
    the driver failing, which is the safe reading.
    """

    def __init__(self, message: str, held: tuple[float, float]) -> None:
        super().__init__(message)
        self.held = held


class DriverConfigError(HalError, SettingError):
    """A driver setting is invalid; `path` names the config key."""


def first_line(error: BaseException | str, limit: int | None = None) -> str:
    """The first line of an error's text, without a closing full stop (DAQmx and YAML errors run
    over many lines), cut at `limit` characters if given; the type name when it has no text."""
    text = str(error).strip()
    if not text:
        return type(error).__name__ if isinstance(error, BaseException) else ""
    line = text.splitlines()[0].rstrip(". ")
    return line if limit is None else line[:limit]
