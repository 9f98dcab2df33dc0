"""`safe-off` and `probe`: one-shot uses of the configured driver, never energising the motor."""

from __future__ import annotations

import math
import signal
import time
from typing import Optional

from hal import DriverContext, create_driver
from rip_daemon.run.clock import MonotonicClock
from rip_daemon.config import Config


def _open_driver(config: Config):
    clock = MonotonicClock()
    context = DriverContext(clock=clock.now, voltage_limit=config.limits.voltage,
                            period_s=config.period_s, plant=config.plant)
    driver = create_driver(config.driver.kind, config.driver.settings, context)
    driver.open()  # raises DriverOpenError (exit 3) with a clear sentence
    return driver


def safe_off(config: Config) -> str:
    """Open the driver, write 0 V, close; returns a sentence saying it was done."""
    driver = _open_driver(config)
    try:
        ok = driver.safe_off()
    finally:
        driver.close()
    if not ok:
        from hal import DriverIOError
        raise DriverIOError(f"{config.driver.kind} driver: the device did not accept 0 V")
    return f"safe-off: 0 V written to the {config.driver.kind} driver"


def probe(config: Config, *, duration: Optional[float], rate_hz: float) -> None:
    """Print live angles with 0 V on the motor, so a person can check signs and zero by hand."""
    driver = _open_driver(config)
    stop = False

    def on_signal(_s, _f) -> None:
        nonlocal stop
        stop = True

    old = signal.signal(signal.SIGINT, on_signal)
    started = time.monotonic()
    print("turn the arm and the pendulum by hand; Ctrl-C ends. alpha: arm (rad, + counter-clockwise "
          "seen from above), beta: pendulum from upright (rad)", flush=True)
    try:
        while not stop and (duration is None or time.monotonic() - started < duration):
            alpha, beta = driver.read()
            driver.write(0.0)
            print(f"alpha {alpha:+8.4f} rad ({math.degrees(alpha):+8.2f} deg)   "
                  f"beta {beta:+8.4f} rad ({math.degrees(beta):+8.2f} deg)", flush=True)
            time.sleep(1.0 / rate_hz)
    finally:
        signal.signal(signal.SIGINT, old)
        driver.close()
