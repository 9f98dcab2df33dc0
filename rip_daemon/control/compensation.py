"""Feedforward against the amplifier deadband and the arm's Coulomb friction (config
`controller.compensation`), so the feedback law sees the plant it was designed for.

- Coulomb friction: add `coulomb` volts in the direction the arm moves (the caller passes the
  rate it expects over the coming period: ObserverLqrController's estimate carried half a
  period ahead); when it is at rest (|rate| < `band`) in the direction the law pushes it, so it
  breaks away as soon as the law asks for a move instead of waiting for the error to grow
  through the friction (a sign(velocity) rule alone leaves a stuck arm uncompensated;
  docs/design.md compares both).
- Deadband: add `deadband` volts in the direction of the total, the exact inverse of an
  amplifier that shrinks its input by the deadband.
The observer is then fed the applied voltage minus this feedforward: what is left is what the
linear model's input means.
"""

from __future__ import annotations

import math

from rip_daemon.config import CompensationConfig


class Compensation:
    """u_law -> u_law + feedforward for the current arm-rate estimate."""

    def __init__(self, config: CompensationConfig) -> None:
        self._deadband = config.deadband
        self._coulomb = config.coulomb
        self._band = config.band

    def __call__(self, u_law: float, alpha_dot_hat: float) -> float:
        """The voltage to command for the law's `u_law`."""
        u = u_law
        if self._coulomb:
            direction = alpha_dot_hat if abs(alpha_dot_hat) >= self._band else u_law
            if direction != 0.0:
                u += math.copysign(self._coulomb, direction)
        if self._deadband and u != 0.0:
            u += math.copysign(self._deadband, u)
        return u
