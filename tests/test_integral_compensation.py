"""Integral action and friction/deadband compensation (issue 10 section 2): the augmented design,
anti-windup and a bumpless start, the feedforward's rules, and what each does on the simulated
rig, read from the simulated plant's true state."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import scipy.linalg

from hal.sim.config import AmplifierConfig, FrictionConfig
from rip_daemon.config import CompensationConfig, IntegralConfig
from rip_daemon.control.compensation import Compensation
from rip_daemon.control.design import DesignError
from rip_daemon.control.observer_lqr import ObserverLqrController
from rip_daemon.run.clock import VirtualClock
from rip_daemon.run.session import build_session, design_from_config, with_sim_driver
from rip_daemon.schema import ConfigError
from tests.conftest import with_sim


def with_controller(config, **changes):
    return dataclasses.replace(config, controller=dataclasses.replace(config.controller, **changes))


def test_the_augmented_lqr_solves_its_own_riccati_equation(paper_config):
    """K_aug = R^-1 B' P with P the stabilising solution for the plant plus z' = alpha."""
    d = design_from_config(with_controller(paper_config, integral=IntegralConfig(10.0)))
    a_aug = np.block([[d.A, np.zeros((4, 1))], [np.array([[1.0, 0, 0, 0]]), np.zeros((1, 1))]])
    b_aug = np.vstack([d.B, [[0.0]]])
    q_aug = np.diag([15.0, 1.0, 0.1, 0.1, 10.0])
    k_aug = np.hstack([d.K, [[d.K_i]]])
    p = scipy.linalg.solve_continuous_are(a_aug, b_aug, q_aug, np.array([[1.0]]))
    np.testing.assert_allclose(k_aug, b_aug.T @ p, rtol=1e-9)
    assert np.all(np.linalg.eigvals(a_aug - b_aug @ k_aug).real < 0)
    assert d.K_i != 0.0 and not np.allclose(d.K, design_from_config(paper_config).K)


def test_a_vanishing_integral_weight_gives_back_the_plain_gains(paper_config):
    plain = design_from_config(paper_config)
    tiny = design_from_config(with_controller(paper_config, integral=IntegralConfig(1e-10)))
    np.testing.assert_allclose(tiny.K, plain.K, rtol=1e-4)


def test_the_stability_check_includes_the_integrator(paper_config):
    """Poles of the loop with z: one more than without, and the check refuses an unstable one."""
    d = design_from_config(with_controller(paper_config, integral=IntegralConfig(10.0)))
    assert len(d.discrete_closed_loop_poles) == 7 and np.max(np.abs(d.discrete_closed_loop_poles)) < 1.0
    with pytest.raises(DesignError, match="integral"):
        design_from_config(with_controller(paper_config, integral=IntegralConfig(1e12)))


def test_integral_action_needs_the_lqr_weights(paper_config):
    from rip_daemon.config import config_from_data
    from tests.test_config_errors import base, check_one_line, with_k

    doc = with_k([-3.873, -49.93, -2.059, -3.63])
    doc["controller"]["integral"] = {"weight": 10}
    with pytest.raises(ConfigError) as info:
        config_from_data(doc)
    check_one_line(info.value, "controller.integral")
    doc = base()
    doc["controller"]["compensation"] = {"deadband": -0.1}
    with pytest.raises(ConfigError, match="controller.compensation.deadband"):
        config_from_data(doc)


def test_engaging_is_bumpless_and_the_integral_holds_while_saturated(paper_config):
    d = design_from_config(with_controller(paper_config, integral=IntegralConfig(10.0)))
    c = ObserverLqrController(d, 10.0)
    c.reset(0.0, 0.0)
    k = d.K.ravel()
    u = c.step(0.0, 0.0, 0.5, enabled=True)  # first engaged tick: z = 0, the state feedback alone
    assert u == pytest.approx(-k[0] * (0.0 - 0.5))
    c.applied(u)
    assert c.integral == pytest.approx(-0.5 * d.period_s)
    for _ in range(50):  # a big error saturates: z must not move
        u = c.step(0.0, 0.0, 5.0, enabled=True)
        assert c.saturated
        c.applied(u)
    assert c.integral == pytest.approx(-0.5 * d.period_s)
    c.step(0.0, 0.0, 0.0, enabled=False)  # outside balancing it holds too, and restarts at 0 on engaging
    assert c.integral == pytest.approx(-0.5 * d.period_s)
    c.reset(0.0, 0.0)
    assert c.step(0.0, 0.0, 0.5, enabled=True) == pytest.approx(-k[0] * (0.0 - 0.5))


@pytest.mark.parametrize("u_law, rate, expected", [
    (0.2, 0.5, 0.2 + 0.6 + 0.65),      # moving forwards: with the motion, then the deadband
    (0.2, -0.5, 0.2 - 0.6 - 0.65),     # moving backwards against a small push: friction first
    (0.2, 0.0, 0.2 + 0.6 + 0.65),      # at rest: in the direction the law pushes
    (-0.2, 0.01, -0.2 - 0.6 - 0.65),   # inside the band counts as at rest
    (0.0, 0.0, 0.0),                   # nothing asked at rest: nothing added
])
def test_the_feedforward_rules(u_law, rate, expected):
    comp = Compensation(CompensationConfig(deadband=0.65, coulomb=0.6, band=0.02))
    assert comp(u_law, rate) == pytest.approx(expected)


RIG = {"friction": FrictionConfig(arm_coulomb=0.003), "amplifier": AmplifierConfig(deadband=0.65)}


def settle(config, seconds=8.0):
    """The true arm error over the second from 6.5 s after a 1 rad step at t = 0."""
    step = dataclasses.replace(config.reference.steps[0], at=0.0, amplitude=1.0)
    config = dataclasses.replace(config, reference=dataclasses.replace(config.reference, steps=(step,)))
    errors = []

    class Probe:
        def poll(self, loop) -> None:
            if 6.5 <= loop.t <= 7.5:
                errors.append(abs(loop.driver.ground_truth()[0] - loop.r))

    s = build_session(with_sim_driver(config), VirtualClock(), engage_at_once=True, services=[Probe()])
    s.run(seconds)
    assert s.loop.supervisor.first_fault is None
    return max(errors)


def test_compensation_ends_the_friction_limit_cycle(paper_config):
    rig = with_sim(paper_config, **RIG)
    assert settle(rig) > 0.5  # the paper's LQR on this rig: a limit cycle of most of a radian
    compensated = with_controller(rig, compensation=CompensationConfig(deadband=0.65, coulomb=0.6))
    assert settle(compensated) < 0.03


def test_integral_action_removes_a_constant_offset(paper_config):
    """An amplifier offset is a constant input disturbance: the LQR alone leaves the arm off by
    about offset / |k1|; the integral brings it back to the setpoint."""
    offset = with_sim(paper_config, amplifier=AmplifierConfig(offset=0.3))
    k1 = abs(design_from_config(paper_config).K.ravel()[0])
    assert settle(offset, 12.0) > 0.5 * 0.3 / k1
    assert settle(with_controller(offset, integral=IntegralConfig(10.0)), 12.0) < 0.02


def test_the_controller_keys_load_from_yaml_and_bad_ones_are_named():
    from rip_daemon.config import config_from_data
    from tests.test_config_errors import base, config_error

    doc = base()
    doc["controller"]["integral"] = {"weight": 10}
    doc["controller"]["compensation"] = {"deadband": 0.65, "coulomb": 0.6}
    cfg = config_from_data(doc)
    assert cfg.controller.integral == IntegralConfig(10.0)
    assert cfg.controller.compensation == CompensationConfig(deadband=0.65, coulomb=0.6, band=0.02)
    for key, value, path, words in [
        ("integral", {"weight": 0}, "controller.integral.weight", "positive"),
        ("integral", {}, "controller.integral.weight", "missing"),
        ("compensation", {"coulomb": -0.1}, "controller.compensation.coulomb", "negative"),
        ("compensation", {"band": 0}, "controller.compensation.band", "positive"),
        ("compensation", {"deadzone": 0.5}, "controller.compensation.deadzone", "unknown key"),
    ]:
        bad = base()
        bad["controller"][key] = value
        config_error(bad, path, words)


def test_design_shows_the_integral_gain_and_the_compensation(tmp_path):
    import json as _json

    import yaml

    from tests.conftest import PAPER_SIM
    from tests.test_cli_bad_input import run_cli

    doc = yaml.safe_load(PAPER_SIM.read_text())
    doc["controller"]["integral"] = {"weight": 10}
    doc["controller"]["compensation"] = {"deadband": 0.65, "coulomb": 0.6}
    path = tmp_path / "c.yaml"
    path.write_text(yaml.safe_dump(doc))
    text = run_cli("design", "--config", str(path), cwd=tmp_path)
    assert text.returncode == 0 and "K_i = " in text.stdout and "compensation: deadband 0.65 V, Coulomb 0.6 V" in text.stdout
    out = _json.loads(run_cli("design", "--config", str(path), "--json", cwd=tmp_path).stdout)
    assert out["K_i"] != 0.0 and out["compensation"] == {"deadband": 0.65, "coulomb": 0.6, "band": 0.02,
                                                         "disturbance_pole": None, "adapt_rate": None,
                                                         "rest_threshold": 0.0}
    assert out["disturbance_observer"] is None


def test_integral_action_survives_the_paper_schedule_once_the_moves_are_shaped(paper_config):
    """Weight 10 winds up through the raw 5 pi/6 step and falls; shaped (min_jerk), it does not."""
    from rip_daemon.config import ShapingConfig
    from rip_daemon.run.simulate import run_simulation

    integral = with_controller(paper_config, integral=IntegralConfig(10.0))
    assert run_simulation(integral, duration=40.0)["fell"]
    shaped = dataclasses.replace(integral, reference=dataclasses.replace(
        integral.reference, shaping=ShapingConfig(kind="min_jerk")))
    result = run_simulation(shaped, duration=40.0)
    assert not result["fell"] and result["fault"] is None
