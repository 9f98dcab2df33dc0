"""The identification experiments, run through the configured driver with the pendulum hanging.

1. rest: 0 V for 0.5 s; the pendulum must hang nearly still (else nothing is driven).
2. pulse: a short arm pulse, then 0 V while the pendulum swings freely and the arm coasts.
3. excitation: a sum of sines on the arm at a bounded voltage plus, 3 s on and 3 s off, a sine at
   the hanging pendulum's natural frequency (from the config's pendulum length), with a pull of
   the arm back towards where it started so it stays within its travel. The resonant part swings
   the pendulum hard, and only its reaction on the arm tells the arm's inertia from the motor's
   gain (the two scale together otherwise).
Every tick records (t, alpha, beta, u) with u the voltage the driver confirmed. Any reading past
the arm limit, or a driver error, ends the experiment at once at 0 V.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Optional

from hal import Driver
from hal.errors import HalError

Row = tuple[float, float, float, float]  # t, alpha, beta, u
SINES_HZ = (0.4, 0.9, 1.7, 2.9, 4.3, 6.1)


@dataclass(frozen=True)
class Plan:
    """What the experiments may do (volts, radians, seconds)."""

    voltage: float = 3.0        # the most the excitation may command
    arm_limit: float = 1.0      # rad either side of the start: stop at once beyond it
    pulse_volts: float = 3.0
    pulse_s: float = 0.15
    swing_s: float = 4.0
    excite_s: float = 12.0
    pull_v_per_rad: float = 3.0  # the pull back towards the start
    resonance_rad_s: float = 10.66  # the hanging pendulum's natural frequency, sqrt(3 g / (2 L2))


class ExperimentStopped(RuntimeError):
    """An experiment ended early (a limit or a driver error); the rows so far are kept."""

    def __init__(self, reason: str, rows: list[Row]) -> None:
        super().__init__(reason)
        self.rows = rows


def excitation(plan: Plan, t: float) -> float:
    """The excitation before the pull and the clip: the sum of sines, plus the gated resonant sine."""
    amp = 0.45 * plan.voltage / math.sqrt(len(SINES_HZ))
    sines = sum(amp * math.sin(2 * math.pi * f * t + 1.3 * k * k) for k, f in enumerate(SINES_HZ))
    resonant = 0.5 * plan.voltage * math.sin(plan.resonance_rad_s * t) if (t % 6.0) < 3.0 else 0.0
    return sines + resonant


def run_experiments(driver: Driver, sleep_until: Callable[[float], None], now: Callable[[], float],
                    period_s: float, plan: Plan, on_phase: Optional[Callable[[str], None]] = None) -> list[Row]:
    """Open the driver, run the three phases, close at 0 V; the recorded rows."""
    rows: list[Row] = []
    with driver:
        t0 = now()
        k = 0
        alpha0 = None

        def tick(u: float) -> tuple[float, float]:
            nonlocal k, alpha0
            sleep_until(t0 + k * period_s)
            try:
                alpha, beta = driver.read()
                if alpha0 is None:
                    alpha0 = alpha
                if abs(alpha - alpha0) > plan.arm_limit:
                    driver.safe_off()
                    raise ExperimentStopped(f"the arm passed {plan.arm_limit:g} rad from its start "
                                            f"(alpha = {alpha:.3f} rad)", rows)
                applied = driver.write(u)
            except HalError as exc:
                driver.safe_off()
                raise ExperimentStopped(f"driver error: {exc}", rows) from None
            rows.append((k * period_s, alpha, beta, applied))
            k += 1
            return alpha, beta

        def phase(name: str, seconds: float, law: Callable[[float, float], float]) -> None:
            if on_phase is not None:
                on_phase(name)
            start = k * period_s
            alpha = rows[-1][1] if rows else 0.0
            while k * period_s < start + seconds - 1e-9:
                alpha, _ = tick(law(k * period_s - start, alpha))

        phase("rest", 0.5, lambda t, a: 0.0)
        hang = math.remainder(rows[-1][2] - math.pi, 2 * math.pi)
        moving = max(abs(r[2] - rows[-1][2]) for r in rows[-20:])
        if abs(hang) > 0.3 or moving > 0.05:
            raise ExperimentStopped(f"the pendulum must hang at rest to start (beta = {rows[-1][2]:.3f} rad, "
                                    f"{hang:+.3f} from hanging, moved {moving:.3f} rad in 0.1 s)", rows)
        phase("pulse", plan.pulse_s, lambda t, a: min(plan.pulse_volts, plan.voltage))
        phase("swing", plan.swing_s, lambda t, a: 0.0)
        phase("excitation", plan.excite_s,
              lambda t, a: max(-plan.voltage, min(plan.voltage, excitation(plan, t) - plan.pull_v_per_rad * (a - alpha0))))
        tick(0.0)
    return rows
