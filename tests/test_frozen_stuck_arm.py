"""The frozen-pendulum count rule on an arm that stiction may hold (rip_daemon/safety/still_count.py):
a balanced pendulum on a stuck arm is not a frozen encoder for longer than frozen_time, a moving or
hard-driven arm is judged as before, and a freeze on a frictional rig is still caught within 0.5 s
(on an arm stiction holds, once the breakaway probe has freed it: tests/test_breakaway_probe.py)."""

from __future__ import annotations

import dataclasses
import math
from typing import Optional

import pytest

from furuta.linear import linearise
from hal.sim.config import AmplifierConfig, FaultConfig, FrictionConfig
from rip_daemon.config import load_config
from rip_daemon.control.reference import Step
from rip_daemon.run.clock import VirtualClock
from rip_daemon.run.session import build_session, with_sim_driver
from rip_daemon.safety.faults import FaultKind, State
from rip_daemon.safety.pendulum_check import FrozenPendulumCheck, PendulumEquation
from rip_daemon.safety.still_count import STUCK_E_FOLDS
from rip_daemon.safety.supervisor import Supervisor
from tests.conftest import REPO

T = 0.005


@pytest.fixture(scope="module")
def friction_config():
    return load_config(REPO / "config" / "friction-sim.yaml")


def supervisor(config, arm_may_stick: bool) -> Supervisor:
    a, b = linearise(config.plant)
    check = FrozenPendulumCheck(PendulumEquation.from_model(a, b), T, max_window_s=config.limits.frozen_time)
    return Supervisor(config.limits, T, engage_at_once=True, pendulum_check=check, arm_may_stick=arm_may_stick)


def fault_time(sup: Supervisor, readings, volts: float, seconds: float):
    """Feed (alpha, beta) readings (a function of the tick) at `volts`; when the first fault came."""
    for k in range(int(round(seconds / T))):
        sup.observe(k * T, *readings(k), volts)
        if sup.state is not State.BALANCING:
            break
    return None if sup.first is None else (sup.first.t, sup.first.kind, sup.first.reason)


def upright_growth(plant) -> float:
    """1/s: a uniform rod (J = m L2^2 / 3) on a fixed pivot falls away from upright as exp(s t),
    s^2 + (Bp / J) s - 3 g / 2 L2 = 0."""
    half_damping = 0.5 * plant.pendulum_damping / (plant.pendulum_mass * plant.pendulum_length ** 2 / 3.0)
    return -half_damping + math.sqrt(half_damping ** 2 + 1.5 * plant.gravity / plant.pendulum_length)


def test_a_balanced_pendulum_on_an_arm_stiction_holds_is_not_a_frozen_encoder(friction_config):
    """Both counts still under 1.3 V (the shipped law's feedforward, below limits.frozen_voltage):
    an arm stiction holds and a pendulum balanced in its count. Not a fault at frozen_time; a fault
    only STUCK_E_FOLDS of the upright's growth later. The same readings without friction in the
    config fault at frozen_time, as before."""
    lim = friction_config.limits
    still = lambda k: (0.2, 0.0)  # noqa: E731
    assert fault_time(supervisor(friction_config, True), still, 1.3, 0.5 + 0.8 * STUCK_E_FOLDS / 12.0) is None
    t, kind, reason = fault_time(supervisor(friction_config, True), still, 1.3, 3.0)
    longest = lim.frozen_time + STUCK_E_FOLDS / upright_growth(friction_config.plant)
    assert kind is FaultKind.FROZEN_ENCODER and "an arm stiction holds" in reason
    assert longest - T < t <= longest + T
    t, kind, reason = fault_time(supervisor(friction_config, False), still, 1.3, 3.0)
    assert kind is FaultKind.FROZEN_ENCODER and "never that still" in reason
    assert t == pytest.approx(lim.frozen_time, abs=1e-9)


def test_a_moving_or_hard_driven_arm_is_judged_as_before(friction_config):
    """The stiction allowance needs the arm count still and |u| under frozen_voltage: an arm that
    moves (here as a still, tilted pendulum would need, so the model check sees nothing) or a
    still one driven at 2.5 V leaves the count rule at frozen_time."""
    p, lim = friction_config.plant, friction_config.limits
    accel = p.gravity * 0.02 / p.arm_length  # the arm-tip acceleration that holds a rod still at 0.02 rad
    moving = lambda k: (1.5 * k * T + 0.5 * accel * (k * T) ** 2, 0.02)  # noqa: E731
    t, kind, reason = fault_time(supervisor(friction_config, True), moving, 0.3, 2.0)
    assert kind is FaultKind.FROZEN_ENCODER and "never that still" in reason
    assert t == pytest.approx(lim.frozen_time, abs=1e-9)
    t, kind, _ = fault_time(supervisor(friction_config, True), lambda k: (0.2, 0.0), lim.frozen_voltage + 0.5, 2.0)
    assert kind is FaultKind.FROZEN_ENCODER and t == pytest.approx(lim.frozen_time, abs=1e-9)
    # the stuck ticks of a hold are the ones not counted: half the ticks still, half moving
    half = lambda k: (0.001 * T * (k // 2), 0.0)  # noqa: E731  # the arm count changes every other tick
    t, kind, _ = fault_time(supervisor(friction_config, True), half, 1.3, 2.0)
    assert kind is FaultKind.FROZEN_ENCODER and t == pytest.approx(2.0 * lim.frozen_time, abs=2 * T)


def sticky_rig(config, coulomb: float, stiction_ratio: float, deadband: float, steps=()) -> object:
    """The shipped frictional law on a rig with this arm friction (N m) and deadband (V)."""
    config = with_sim_driver(config)
    sim = dataclasses.replace(config.driver.settings, friction=FrictionConfig(arm_coulomb=coulomb,
                              arm_stiction=coulomb * stiction_ratio), amplifier=AmplifierConfig(deadband=deadband))
    return dataclasses.replace(config, driver=dataclasses.replace(config.driver, sections={"sim": sim}),
                               reference=dataclasses.replace(config.reference, steps=tuple(steps)))


HOLDS_AND_STEPS = (Step(at=0.0, amplitude=0.5), Step(at=2.5, amplitude=-0.5))
# the config's own friction with stiction 1.5x; Coulomb -20 % with stiction 1.45x (N m, ratio, V)
RIGS = ((0.0030, 1.5, 0.65), (0.0024, 1.45, 0.64))


class StillArmHolds:
    """The pendulum-count holds while balancing, and of each the time the arm count stood still too."""

    def __init__(self) -> None:
        self.prev = None
        self.since = 0.0
        self.still = 0.0
        self.holds: list[tuple[float, float]] = []

    def poll(self, loop) -> None:
        prev, self.prev = self.prev, (loop.alpha, loop.beta)
        if prev is None or loop.beta != prev[1] or loop.supervisor.state != "balancing":
            if prev is not None and loop.t - self.since > 0.2:
                self.holds.append((loop.t - self.since, self.still))
            self.since, self.still = loop.t, 0.0
        elif loop.alpha == prev[0]:
            self.still += T


def test_a_frictional_rig_balancing_through_holds_and_steps_is_not_a_frozen_encoder(friction_config):
    """Two rigs of the family whose stiction holds the arm still for long stretches: 5 s of holds
    and 0.5 rad steps without a fault, through holds of the pendulum count on a still arm. In 30 s
    of the same these rigs hold one count for up to 0.43-0.61 s with the arm still, which the old
    rule faulted at 0.5 s (benchmarks/frozen_encoder_rigs.py counts them over the family; the
    synthetic test above is the exact case)."""
    long_holds = []
    for rig in RIGS:
        holds = StillArmHolds()
        s = build_session(sticky_rig(friction_config, *rig, steps=HOLDS_AND_STEPS), VirtualClock(),
                          engage_at_once=True, services=[holds])
        s.run(5.0)
        assert s.loop.supervisor.first is None, (rig, s.loop.supervisor.first)
        long_holds += [h for h in holds.holds if h[0] > 0.25 and h[1] > 0.9 * h[0]]
    assert long_holds  # the allowance had still-arm holds to judge


FREEZES = (0.9, 1.35, 1.8, 2.3)  # s: through a step and its hold


def freeze_run(config, rig: tuple, at: float, probe_s: Optional[float] = None):
    """The pendulum count frozen at `at` on `rig` (`probe_s`: limits.stuck_arm_probe, None the
    config's): the first fault, and each tick's time, the sim's voltage and the ramps started."""
    cfg = sticky_rig(config, *rig, steps=HOLDS_AND_STEPS)
    sim = dataclasses.replace(cfg.driver.settings, faults=(FaultConfig(at=at, kind="frozen_pendulum_encoder"),))
    limits = cfg.limits if probe_s is None else dataclasses.replace(cfg.limits, stuck_arm_probe=probe_s)
    cfg = dataclasses.replace(cfg, limits=limits, driver=dataclasses.replace(cfg.driver, sections={"sim": sim}))
    rows: list[tuple[float, float, int]] = []

    class Motor:
        def poll(self, loop) -> None:
            rows.append((loop.t, loop.driver.applied_voltage, loop.supervisor.stuck_arm_probes))

    s = build_session(cfg, VirtualClock(), engage_at_once=True, services=[Motor()])
    s.run(at + 1.5)
    return s.loop.supervisor.first, rows


def test_a_frozen_pendulum_encoder_on_a_frictional_rig_is_caught(friction_config):
    """Caught within 0.5 s of the freeze, the motor cut from that tick (the sim's voltage), most
    within 0.3 s (benchmarks/frozen_encoder_rigs.py measures the distribution over the family).
    These moments do not need the breakaway probe; the freezes on a stuck arm that do are
    tests/test_breakaway_probe.py's."""
    within = 0
    for rig in RIGS:
        for at in FREEZES[::2] if rig is RIGS[1] else FREEZES[1::2]:
            first, rows = freeze_run(friction_config, rig, at)
            assert first is not None and first.kind is FaultKind.FROZEN_ENCODER, (rig, at, first)
            assert at < first.t <= at + 0.5 + 1e-9, (rig, at, first.t)
            assert all(v == 0.0 for t, v, _ in rows if t >= first.t - 1e-9), (rig, at)
            within += first.t <= at + 0.3 + 1e-9
    assert within >= 3
