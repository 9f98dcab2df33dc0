"""`controller.compensation.adapt_rate` and `rest_threshold` (issue 20 section 3): the friction and
deadband amplitudes learnt from the disturbance estimate, bounded and restarted safely, and a
stuck arm left alone; on a rig 30 % off the config's, read from the simulated plant's true state."""

from __future__ import annotations

import dataclasses
import math
import random

import pytest

from hal.sim.config import AmplifierConfig, FrictionConfig
from rip_daemon.config import CompensationConfig, load_config
from rip_daemon.control.compensation import Compensation
from rip_daemon.control.observer_lqr import ObserverLqrController
from rip_daemon.run.clock import VirtualClock
from rip_daemon.run.session import build_session, design_from_config, with_sim_driver
from tests.conftest import REPO

CONFIG = CompensationConfig(deadband=0.65, coulomb=0.6, disturbance_pole=-60.0, adapt_rate=3.0)
DT = 0.005


def residual(comp: Compensation, u_law: float, rate: float, coulomb: float, deadband: float) -> float:
    """Command through `comp`, then the input disturbance a sliding arm's plant shows against the
    linear model: what the amplifier takes off (deadband) and the friction (against the motion),
    plus what was fed forward (the model is told u_law only)."""
    u = comp(u_law, rate)
    motor = math.copysign(max(abs(u) - deadband, 0.0), u)
    return motor - math.copysign(coulomb, rate) - u_law


@pytest.mark.parametrize("truth", [(0.78, 0.845), (0.42, 0.455), (0.42, 0.845)])
def test_the_amplitudes_converge_to_the_rigs_from_the_configs(truth):
    """Sliding ticks, pushing with the motion and braking against it (so the two terms' signs
    differ sometimes and each amplitude is told apart): the learnt pair ends near the truth."""
    comp, rng = Compensation(CONFIG), random.Random(1)
    for _ in range(6000):  # 30 s of 200 Hz ticks
        rate = rng.choice((-1.0, 1.0)) * rng.uniform(0.05, 1.0)
        u_law = rng.uniform(-1.5, 1.5)
        d = residual(comp, u_law, rate, *truth)
        comp.learn(d, DT)
    assert comp.coulomb == pytest.approx(truth[0], abs=0.03)
    assert comp.deadband == pytest.approx(truth[1], abs=0.03)


def test_the_amplitudes_stay_bounded_and_restart_from_the_config():
    comp = Compensation(CONFIG)
    comp(0.5, 1.0)                            # a sliding tick: both terms +
    for _ in range(10000):
        comp.learn(-10.0, DT)                 # an estimate that says "far too little" forever
    assert comp.coulomb == pytest.approx(1.2) and comp.deadband == pytest.approx(1.3)  # 2x the config's
    for _ in range(10000):
        comp.learn(10.0, DT)
    assert comp.coulomb == 0.0 and comp.deadband == 0.0
    comp.learn(float("nan"), DT)
    assert comp.coulomb == 0.0
    comp.restart()
    assert (comp.coulomb, comp.deadband) == (0.6, 0.65)


def test_a_stuck_arm_teaches_nothing():
    """At rest the disturbance is the friction holding the arm, not its sliding level."""
    comp = Compensation(CONFIG)
    comp(0.5, 0.0)
    comp.learn(-1.0, DT)
    assert (comp.coulomb, comp.deadband) == (0.6, 0.65)
    off = Compensation(dataclasses.replace(CONFIG, adapt_rate=None))
    off(0.5, 1.0)
    off.learn(-1.0, DT)
    assert (off.coulomb, off.deadband) == (0.6, 0.65)


@pytest.mark.parametrize("u_law, rate, expected", [
    (0.05, 0.0, 0.05),                 # at rest, asked for less than the threshold: nothing added
    (-0.05, 0.01, -0.05),              # inside the band counts as at rest
    (0.15, 0.0, 0.15 + 0.6 + 0.65),    # asked for more: the break-away push
    (0.05, 0.5, 0.05 + 0.6 + 0.65),    # sliding: the threshold does not apply
    (0.05, -0.5, 0.05 - 0.6 - 0.65),
])
def test_the_rest_threshold_leaves_a_stuck_arm_alone(u_law, rate, expected):
    comp = Compensation(CompensationConfig(deadband=0.65, coulomb=0.6, rest_threshold=0.1))
    assert comp(u_law, rate) == pytest.approx(expected)


def test_the_controller_restarts_the_learning_on_each_engagement(paper_config):
    cfg = dataclasses.replace(paper_config, controller=dataclasses.replace(paper_config.controller,
                                                                           compensation=CONFIG))
    c = ObserverLqrController(design_from_config(cfg), 10.0, CONFIG)
    c.reset(0.0, 0.0)
    c._compensate.coulomb = 1.1                # as after learning
    c.step(0.0, 0.0, 0.0, enabled=False)
    c.step(0.0, 0.0, 0.0)                      # engaging
    assert c._compensate.coulomb == 0.6
    c._compensate.deadband = 0.1
    c.reset(0.0, 0.0)                          # a catch after a fall
    assert c._compensate.deadband == 0.65


def test_adapt_rate_needs_the_disturbance_observer():
    from tests.test_config_errors import base, config_error

    bad = base()
    bad["controller"]["compensation"] = {"deadband": 0.65, "coulomb": 0.6, "adapt_rate": 3}
    config_error(bad, "controller.compensation.adapt_rate", "disturbance_pole")
    negative = base()
    negative["controller"]["compensation"] = {"disturbance_pole": -60, "rest_threshold": -0.1}
    config_error(negative, "controller.compensation.rest_threshold", "negative")


MISMATCHED = {"friction": FrictionConfig(arm_coulomb=0.0039, arm_stiction=0.0039 * 1.5),
              "amplifier": AmplifierConfig(deadband=0.845)}   # Coulomb and deadband 30 % over the config's
UNDER = {"friction": FrictionConfig(arm_coulomb=0.0021, arm_stiction=0.0021 * 1.3),
         "amplifier": AmplifierConfig(deadband=0.455)}        # and 30 % under
IDEAL = {"friction": None, "amplifier": None}
SHIPPED = load_config(REPO / "config" / "friction-sim.yaml")


def hold(compensation, x0, rig, seconds=7.0):
    """A 1 rad step at t = 0 from `x0` on `rig` with the friction config's law (`compensation`
    in place of its own): rows (t, r, true alpha, the motor's volts from the simulated amplifier)."""
    step = dataclasses.replace(SHIPPED.reference.steps[0], at=0.0, amplitude=1.0)
    config = dataclasses.replace(
        SHIPPED, controller=dataclasses.replace(SHIPPED.controller, compensation=compensation),
        reference=dataclasses.replace(SHIPPED.reference, steps=(step,)),
        limits=dataclasses.replace(SHIPPED.limits, frozen_time=100.0, frozen_residual=100.0))  # section 5's rules apart
    config = with_sim_driver(config, initial_state=x0)
    sim = dataclasses.replace(config.driver.settings, **rig)
    config = dataclasses.replace(config, driver=dataclasses.replace(config.driver, sections={"sim": sim}))
    rows = []

    class Probe:
        def poll(self, loop) -> None:
            rows.append((loop.t, loop.r, loop.driver.ground_truth()[0], loop.driver.applied_voltage))

    s = build_session(config, VirtualClock(), engage_at_once=True, services=[Probe()])
    s.run(seconds)
    assert s.loop.supervisor.first_fault is None
    return rows


def hold_error(compensation, x0, rig=MISMATCHED) -> float:
    """The largest true arm error 6-7 s after the step."""
    return max(abs(a - r) for t, r, a, _ in hold(compensation, x0, rig) if 6.0 <= t <= 7.0)


def chatter(compensation, x0, rig) -> tuple[float, float]:
    """While holding (3-7 s after the step): the motor's RMS volts and its sign reversals a second."""
    volts = [v for t, _, _, v in hold(compensation, x0, rig) if 3.0 <= t <= 7.0]
    signs = [v > 0.0 for v in volts if v != 0.0]
    flips = sum(a != b for a, b in zip(signs, signs[1:]))
    return math.sqrt(sum(v * v for v in volts) / len(volts)), flips / 4.0


STARTS = [(0.01, -0.015, 0.0, 0.03), (-0.012, 0.008, -0.04, 0.0), (0.0, 0.018, 0.02, -0.02)]
FIXED = dataclasses.replace(SHIPPED.controller.compensation, adapt_rate=None, rest_threshold=0.0)  # issue 10's law


@pytest.mark.parametrize("x0", STARTS)
def test_on_a_rig_30_percent_over_the_learnt_law_holds_where_the_fixed_one_hunts(x0):
    """benchmarks/friction_compensation.py: over 10 starts on this rig the fixed law's error is
    0.041-0.045 rad, the shipped (learning) law's p95 0.014-0.017 rad (docs/benchmarks.md)."""
    assert hold_error(SHIPPED.controller.compensation, x0) < 0.025
    assert hold_error(FIXED, x0) > 0.03


@pytest.mark.parametrize("x0", STARTS[:2])
def test_holding_the_motor_reverses_less_than_on_the_ideal_plant_and_buzzes_less_than_before(x0):
    """The ideal plant's voltage reverses about 33 times a second (the encoders' quantisation);
    the shipped law's motor voltage 7-18 times on the benchmark's rigs. Its RMS (not yet within
    twice the ideal plant's 0.14 V: docs/design.md) is about half the fixed law's on a rig 30 %
    under the config (0.40 V against 0.76 V)."""
    _, ideal_flips = chatter(None, x0, IDEAL)
    rms, flips = chatter(SHIPPED.controller.compensation, x0, UNDER)
    fixed_rms, _ = chatter(FIXED, x0, UNDER)
    assert flips < 0.75 * ideal_flips
    assert rms < 0.75 * fixed_rms


def test_design_shows_the_learning_and_the_rest_threshold() -> None:
    """`design` (text and --json) shows the whole compensation as configured, the learning and the
    rest threshold included (commission writes them; design is how to read them back)."""
    from rip_daemon.reports.design_report import law_dict, law_text

    comp = law_dict(SHIPPED)["compensation"]
    assert (comp["adapt_rate"], comp["rest_threshold"]) == (SHIPPED.controller.compensation.adapt_rate,
                                                            SHIPPED.controller.compensation.rest_threshold)
    text = law_text(SHIPPED)
    assert "learnt online at 3 1/s" in text and "a stuck arm left alone below 0.4 V" in text
