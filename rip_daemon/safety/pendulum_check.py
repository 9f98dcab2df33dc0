"""A frozen pendulum encoder caught from physics: while the pendulum count stands still, the
arm's measured motion says where the pendulum must have gone.

The linear model's pendulum row minus `b3/b2` times its arm row eliminates the motor voltage
(and any disturbance entering with it), which leaves the pendulum's equation in terms of the
arm's acceleration alone:

    beta'' = coupling * alpha'' + gravity * beta + damping * beta'

While the count is held at beta0, the pendulum's true offset e = beta - beta0 obeys

    e[k+1] - 2 e[k] + e[k-1] = coupling (alpha[k+1] - 2 alpha[k] + alpha[k-1])
                               + dt^2 gravity (e[k] + beta0) + dt damping (e[k] - e[k-1])

(the equation above, sampled; exact for a still pendulum on a uniformly accelerating arm). The
start of a hold leaves e[0] and e[1] unknown, so the check fits the recursion's two free
solutions to the hold by least squares and asks how far the part forced by the measured arm and
beta0 lies from them at the latest sample. A balanced pendulum that truly stays inside one count
keeps that residual within about one count; a pendulum whose encoder froze while the arm, driven
by a controller that no longer sees it, swings it away does not. docs/design.md gives figures.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Optional


@dataclass(frozen=True)
class PendulumEquation:
    """The voltage-free pendulum equation: beta'' = coupling alpha'' + gravity beta + damping beta'."""

    coupling: float   # 1/1: how the arm's acceleration drags the pendulum (-1.5 L1/L2 here)
    gravity: float    # 1/s^2: the upright pendulum's gravity term
    damping: float    # 1/s: the pendulum's own damping

    @classmethod
    def from_model(cls, a: Any, b: Any) -> Optional["PendulumEquation"]:
        """From the linear model (A 4x4, B 4x1, x = [alpha, beta, alpha', beta']); None when the
        voltage does not reach the arm (nothing to eliminate it with)."""
        b_arm, b_pend = float(b[2][0]), float(b[3][0])
        if b_arm == 0.0:
            return None
        k = b_pend / b_arm
        return cls(coupling=k, gravity=float(a[3][1]) - k * float(a[2][1]),
                   damping=float(a[3][3]) - k * float(a[2][3]))


class FrozenPendulumCheck:
    """The residual of the still-count hypothesis over the current hold, updated once a tick."""

    def __init__(self, equation: PendulumEquation, period_s: float, max_window_s: float) -> None:
        self.eq = equation
        self.dt = period_s
        self.max_samples = max(3, int(round(max_window_s / period_s)))
        self.samples = 0
        self.held_for = 0.0
        self._beta0 = 0.0
        self._alphas = (0.0, 0.0)               # the last two arm readings
        self._forced = (0.0, 0.0)               # the last two samples of each solution
        self._free1 = (1.0, 0.0)
        self._free2 = (0.0, 1.0)
        self._sums = [0.0] * 6

    def restart(self, alpha: float, beta: float) -> None:
        """A new hold begins at this reading (the count changed, or balancing began)."""
        self._beta0 = beta
        self._alphas = (alpha, alpha)
        self._sums = [0.0] * 6
        self.samples = 0
        self.held_for = 0.0
        self._accumulate(0.0, 1.0, 0.0)

    def add(self, alpha: float) -> float:
        """One more tick of the same pendulum count: the residual (rad) at this sample."""
        self.held_for += self.dt
        if self.samples >= self.max_samples:  # a long hold (only at exactly 0 V): start afresh
            held_for = self.held_for
            self.restart(alpha, self._beta0)
            self.held_for = held_for
            return 0.0
        older, old = self._alphas
        self._alphas = (old, alpha)
        if self.samples == 1:  # e[0] and e[1] are the free solutions' starting values
            return self._accumulate(0.0, 0.0, 1.0)
        arm = self.eq.coupling * (alpha - 2.0 * old + older)
        return self._accumulate(self._step(self._forced, arm, self._beta0),
                                self._step(self._free1, 0.0, 0.0), self._step(self._free2, 0.0, 0.0))

    def _step(self, last_two: tuple[float, float], arm: float, beta0: float) -> float:
        e_prev, e = last_two
        dt = self.dt
        return 2.0 * e - e_prev + arm + dt * dt * self.eq.gravity * (e + beta0) + dt * self.eq.damping * (e - e_prev)

    def _accumulate(self, forced: float, f1: float, f2: float) -> float:
        self._forced = (self._forced[1], forced)
        self._free1 = (self._free1[1], f1)
        self._free2 = (self._free2[1], f2)
        s = self._sums
        s[0] += f1 * f1
        s[1] += f1 * f2
        s[2] += f2 * f2
        s[3] += f1 * forced
        s[4] += f2 * forced
        s[5] += forced * forced
        self.samples += 1
        det = s[0] * s[2] - s[1] * s[1]
        if self.samples < 3 or det <= 1e-12 * s[0] * s[2]:
            return 0.0
        c1 = (s[1] * s[4] - s[2] * s[3]) / det  # least squares: forced + c1 f1 + c2 f2 ~ 0
        c2 = (s[1] * s[3] - s[0] * s[4]) / det
        return abs(forced + c1 * f1 + c2 * f2)
