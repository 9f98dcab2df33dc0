"""The controller interface the loop runs: what any control law (observer + LQR, a mode manager
for swing-up, an estimator under comparison) must offer, and nothing more."""

from __future__ import annotations

from typing import Optional, Protocol, runtime_checkable

from rip_daemon.control.reference import Setpoint


@runtime_checkable
class Controller(Protocol):
    """A discrete control law called once per tick with the measured angles and the reference.

    `step` returns the voltage it wants (already saturated at the configured limit); with
    `enabled` false it returns 0 V but keeps its estimators tracking the plant; with
    `swinging_up` (the supervisor's state `swinging_up`) it pumps, if it can, else returns 0 V.
    Only when `reference.shaping` is on does the loop pass `nominal=` (a `Setpoint`: the planned
    state and voltage along the move, which the law must track); a law that cannot is not run
    with shaping. After each step
    the velocity estimates and whether the output saturated are readable as attributes; then
    `applied` tells it the voltage the motor really got (what the driver confirmed; when the
    driver could not say, the loop passes the last voltage it did confirm), which is what its
    estimators must integrate. A law may also offer `propagate(missed)`: after a host stall of
    `missed` periods the loop calls it before the next step, to predict its estimators over them
    under the voltage the device held (without it they step once, docs/design.md "Host stalls");
    after a breakaway ramp it is called as `propagate(missed, held_excess=V)`, V being what the held
    write had beyond the voltage `applied()` was given.
    """

    alpha_dot_hat: float
    beta_dot_hat: float
    saturated: bool

    def reset(self, alpha: float, beta: float) -> None:
        """Start the estimators at the reading (alpha, beta), with zero velocity estimates."""
        ...

    def step(self, alpha: float, beta: float, r: float, enabled: bool = True,
             swinging_up: bool = False, nominal: Optional[Setpoint] = None) -> float:
        """One tick: estimate and compute the voltage; returns the voltage."""
        ...

    def applied(self, u: float) -> None:
        """The voltage the motor got this tick: advance the estimators with it."""
        ...
