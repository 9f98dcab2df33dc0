"""The model-based frozen-pendulum check: physics it must agree with, faults it must catch, and
normal balancing (disturbed, on a plant the design got wrong) it must leave alone."""

from __future__ import annotations

import dataclasses
import math

import pytest

from furuta.linear import linearise
from hal.sim.config import DisturbanceConfig, FaultConfig
from rip_daemon.run.clock import VirtualClock
from rip_daemon.run.session import build_session, with_sim_driver
from rip_daemon.safety.faults import FaultKind, State
from rip_daemon.safety.pendulum_check import FrozenPendulumCheck, PendulumEquation
from rip_daemon.safety.supervisor import Supervisor
from tests.conftest import with_sim

T = 0.005


def equation(config) -> PendulumEquation:
    a, b = linearise(config.plant)
    return PendulumEquation.from_model(a, b)


def test_the_voltage_free_equation_is_a_rod_on_an_accelerating_pivot(paper_config):
    """Eliminating the voltage must leave a uniform rod (inertia m L^2 / 3 about its end) whose
    pivot is carried round by the arm: beta'' = 3/(2 L2) (g beta - L1 alpha'') - Bp/J beta'."""
    p = paper_config.plant
    eq = equation(paper_config)
    assert eq.coupling == pytest.approx(-1.5 * p.arm_length / p.pendulum_length, rel=1e-12)
    assert eq.gravity == pytest.approx(1.5 * p.gravity / p.pendulum_length, rel=1e-12)
    inertia = p.pendulum_mass * p.pendulum_length ** 2 / 3.0
    assert eq.damping == pytest.approx(-p.pendulum_damping / inertia, rel=1e-12)


def held_count_residuals(eq: PendulumEquation, beta0: float, arm_accel: float, seconds: float) -> list[float]:
    check = FrozenPendulumCheck(eq, T, max_window_s=1.0)
    check.restart(0.0, beta0)
    return [check.add(0.5 * arm_accel * (k * T) ** 2) for k in range(1, int(round(seconds / T)) + 1)]


def test_an_arm_that_holds_the_pendulum_still_is_consistent(paper_config):
    """The arm accelerating exactly as a still, tilted pendulum needs (coupling alpha'' = -g_b beta0)."""
    eq = equation(paper_config)
    beta0 = 0.02
    residuals = held_count_residuals(eq, beta0, -eq.gravity * beta0 / eq.coupling, 0.4)
    assert max(residuals) < 2e-4  # well under one count (3.07 mrad)


def test_a_still_arm_cannot_hold_a_tilted_pendulum(paper_config):
    """At 0.05 rad with the arm at rest, gravity alone moves the pendulum by centimetres in 0.3 s."""
    residuals = held_count_residuals(equation(paper_config), 0.05, 0.0, 0.3)
    assert max(residuals) > 3 * paper_config.limits.frozen_residual


def test_the_supervisor_faults_when_the_arm_says_the_pendulum_moved(paper_config):
    eq = equation(paper_config)
    sup = Supervisor(paper_config.limits, T, engage_at_once=True,
                     pendulum_check=FrozenPendulumCheck(eq, T, max_window_s=paper_config.limits.frozen_time))
    t = 0.0
    for k in range(int(0.3 / T)):  # the count stays at 0 while the arm swings off at 20 rad/s^2
        sup.observe(t, 0.5 * 20.0 * t * t, 0.0, 0.3)
        t += T
        if sup.state is not State.BALANCING:
            break
    assert sup.first is not None and sup.first.kind is FaultKind.FROZEN_ENCODER
    assert "arm's motion" in sup.first.reason and sup.first.t < 0.3


def run_with_truth(config, seconds: float):
    applied: list[tuple[float, float]] = []  # (t, the simulated motor's voltage): the device side

    class MotorProbe:
        def poll(self, loop) -> None:
            applied.append((loop.t, loop.driver.applied_voltage))

    session = build_session(with_sim_driver(config), VirtualClock(), engage_at_once=True, services=[MotorProbe()])
    session.run(seconds)
    return session.loop.supervisor, applied


@pytest.mark.parametrize("at", [2.0, 11.1, 25.0])
def test_a_frozen_pendulum_encoder_is_caught_within_0_3_s_and_the_motor_cut(paper_config, at):
    cfg = with_sim(paper_config, faults=(FaultConfig(at=at, kind="frozen_pendulum_encoder"),))
    sup, applied = run_with_truth(cfg, at + 1.0)
    assert sup.first is not None and sup.first.kind is FaultKind.FROZEN_ENCODER, sup.first
    assert "arm's motion" in sup.first.reason
    assert at < sup.first.t <= at + 0.3
    assert all(v == 0.0 for t, v in applied if t >= sup.first.t - 1e-9)
    assert any(v != 0.0 for t, v in applied if at <= t < sup.first.t)


def off_by_ten_percent(plant):
    names = [f.name for f in dataclasses.fields(plant) if f.name != "gravity"]
    return dataclasses.replace(plant, **{n: getattr(plant, n) * (1.1 if i % 2 else 0.9) for i, n in enumerate(names)})


@pytest.mark.parametrize("truth", ["design", "10 % off"])
def test_disturbed_balancing_on_a_mismatched_plant_is_not_a_frozen_encoder(paper_config, truth):
    plant = paper_config.plant if truth == "design" else off_by_ten_percent(paper_config.plant)
    cfg = with_sim(paper_config, plant=plant, seed=3, disturbance=DisturbanceConfig("random", 0.5, 10.0))
    sup, _ = run_with_truth(cfg, 40.0)
    assert sup.first is None or sup.first.kind is not FaultKind.FROZEN_ENCODER, sup.first
    assert not math.isnan(sup.limits.frozen_residual)
