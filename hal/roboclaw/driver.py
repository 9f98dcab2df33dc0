"""The RoboClaw driver: one motor on M1, the arm encoder on EN1, the pendulum encoder on EN2.

Open checks the device (version, serial timeout, supply) and zeroes the encoders; a tick turns
counts (command 78) into angles and volts into a duty (command 32) over `hal.roboclaw.link`.
A read that fails in a tick raises ReadingMissed with the last good reading in `held`, so a
missed sample is never passed off as fresh; `max_failed_ticks` failed ticks in a row end the
link (0 V attempted, port closed, DriverIOError naming the reason).
"""

from __future__ import annotations

import logging
from typing import Optional

from hal.base import Driver, DriverContext
from hal.errors import DriverOpenError, ReadingMissed
from hal.roboclaw import protocol as p
from hal.roboclaw.config import RoboclawConfig
from hal.roboclaw.link import ACK_BYTES, ENCODERS_REPLY_BYTES, LinkStats, MissedTick, RoboclawLink, expect_ack

log = logging.getLogger("hal.roboclaw")

MIN_SUPPLY_V = 2.0             # below this the motor supply is off (USB alone powers the logic)

class RoboclawDriver(Driver):
    """A Furuta pendulum on a Basicmicro RoboClaw in packet serial mode, through pyserial."""

    kind = "roboclaw"

    def __init__(self, config: RoboclawConfig, context: DriverContext) -> None:
        super().__init__(context)
        self._config = config
        self._link = RoboclawLink(config, context.period_s)
        self._supply = 0.0
        self._arm_offset = 0
        self._pendulum_offset = 0
        self._last_reading = (0.0, 0.0)
        self.version: Optional[str] = None
        self.supply_voltage: Optional[float] = None
        self.serial_timeout_units = p.timeout_units(config.timeout_ms)
        self.messages: tuple[str, ...] = ()   # what open found (version, supply, timeout), to log
        self.warnings: tuple[str, ...] = ()   # the subset a person should act on

    # ----- driver hooks ----------------------------------------------------------------
    def _open(self) -> None:
        cfg, link = self._config, self._link
        messages = [link.open()]
        warnings: list[str] = []
        try:
            self.version = link.open_exchange(p.read_request(cfg.address, p.CMD_READ_VERSION), None,
                                              lambda r: p.parse_version(cfg.address, r),
                                              "the firmware version (command 21)")
            messages.append(f"RoboClaw at address {cfg.address} on {cfg.port}: {self.version}")
            self._arm_serial_timeout(messages)
            self._check_supply(messages, warnings)
            if cfg.read_budget + cfg.write_budget > 1.0:
                warnings.append(f"driver.roboclaw.read_budget + write_budget = "
                                f"{cfg.read_budget + cfg.write_budget:g} periods: a tick with retries can "
                                f"take longer than the loop period (only sensible on a virtual clock)")
            counts = link.open_exchange(p.read_request(cfg.address, p.CMD_READ_ENCODERS), ENCODERS_REPLY_BYTES,
                                        lambda r: p.parse_encoders(cfg.address, r), "the encoders (command 78)")
            self._set_offsets(counts)
            link.zero_at_open()
        except BaseException:
            link.close()
            raise
        self.messages = tuple(messages)
        self.warnings = tuple(warnings)
        for text in messages:
            log.info("%s", text)
        for text in warnings:
            log.warning("%s", text)

    def _read(self) -> tuple[float, float]:
        try:
            counts = self._link.read_encoders()
        except MissedTick as missed:
            raise ReadingMissed(f"roboclaw driver: no valid encoder reply this tick ({missed}); "
                                f"holding the last good reading", self._last_reading) from None
        self._last_reading = self._angles(counts)
        return self._last_reading

    def _write(self, volts: float) -> None:
        self._link.write_duty(p.volts_to_duty(self._config.motor_sign * volts, self._supply))

    def _close(self) -> None:
        self._link.close()

    # ----- what open found and what the link saw ---------------------------------------
    @property
    def serial_timeout_ms(self) -> int:
        """The device's serial timeout as armed (command 14 counts in 100 ms)."""
        return self.serial_timeout_units * p.SERIAL_TIMEOUT_UNIT_MS

    # What the link saw, read from the link (the one place these live):
    @property
    def port_open(self) -> bool:
        """False after close or after the link was given up."""
        return self._link.port_open

    @property
    def lost_reason(self) -> Optional[str]:
        """Why the link was given up, if it was."""
        return self._link.lost_reason

    @property
    def stats(self) -> LinkStats:
        """The link's counters since the last open."""
        return self._link.stats

    @property
    def low_latency(self) -> bool:
        """Whether ASYNC_LOW_LATENCY was accepted at open."""
        return self._link.low_latency

    @property
    def duty(self) -> int:
        """The last duty the device acknowledged."""
        return self._link.duty

    @property
    def zero_attempts(self) -> int:
        """0 V attempts made while giving the link up."""
        return self._link.zero_attempts

    @property
    def zero_acknowledged(self) -> Optional[bool]:
        """None until a give-up tried 0 V; then whether it was acknowledged."""
        return self._link.zero_acknowledged

    # ----- open helpers ----------------------------------------------------------------
    def _arm_serial_timeout(self, messages: list[str]) -> None:
        """Command 14: the device stops the motor by itself when the host goes quiet."""
        cfg = self._config
        units = self.serial_timeout_units
        self._link.open_exchange(p.serial_timeout_packet(cfg.address, units), ACK_BYTES, expect_ack,
                                 "the serial timeout (command 14)")
        text = f"serial timeout armed: the RoboClaw stops the motor after {units * 100} ms without commands"
        if units * p.SERIAL_TIMEOUT_UNIT_MS != cfg.timeout_ms:
            text += f" (driver.roboclaw.timeout_ms {cfg.timeout_ms} rounded up to the device's 100 ms steps)"
        messages.append(text)

    def _check_supply(self, messages: list[str], warnings: list[str]) -> None:
        """The volts that full duty means: configured, or the main battery (command 24)."""
        cfg, limit = self._config, self._context.voltage_limit
        if cfg.supply_voltage is not None:
            supply, source = float(cfg.supply_voltage), "driver.roboclaw.supply_voltage"
        else:
            supply = self._link.open_exchange(p.read_request(cfg.address, p.CMD_READ_MAIN_BATTERY), 4,
                                              lambda r: p.parse_battery(cfg.address, r),
                                              "the main battery voltage (command 24)")
            source = "the main battery (command 24)"
            if supply < MIN_SUPPLY_V:
                raise DriverOpenError(f"roboclaw driver: the main battery reads {supply:.1f} V on {cfg.port}: "
                                      f"the motor supply is off or not connected to B+/B-.")
        self.supply_voltage = self._supply = supply
        messages.append(f"motor supply {supply:.1f} V from {source}; duty = u / {supply:.1f} V x 32767")
        if supply < limit:
            warnings.append(f"the motor supply ({supply:.1f} V, {source}) cannot deliver limits.voltage "
                            f"{limit:g} V: commands above {supply:.1f} V saturate at full duty")

    def _set_offsets(self, counts: tuple[int, int]) -> None:
        """Zero the encoders named by zero_at_open at their present counts."""
        mode = self._config.zero_at_open
        self._arm_offset = counts[0] if mode in ("arm", "both") else 0
        self._pendulum_offset = counts[1] if mode == "both" else 0
        self._last_reading = self._angles(counts)

    # ----- counts -> angles ------------------------------------------------------------
    def _angles(self, counts: tuple[int, int]) -> tuple[float, float]:
        """EN1/EN2 counts -> (alpha, beta) with the rig's signs, offsets and pendulum zero."""
        cfg = self._config
        alpha = p.counts_to_radians(counts[0] - self._arm_offset, cfg.counts_per_rev, cfg.arm_sign)
        beta = p.pendulum_from_counts(counts[1] - self._pendulum_offset, cfg.counts_per_rev,
                                      cfg.pendulum_sign, cfg.pendulum_zero)
        return (alpha, beta)


__all__ = ["LinkStats", "RoboclawDriver"]
