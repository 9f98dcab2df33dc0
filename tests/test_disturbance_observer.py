"""`controller.compensation.disturbance_pole`: the observer also estimates a voltage disturbance
at the plant input and the law cancels it; and the friction's direction taken from the arm rate
predicted half a period ahead. Plant-side figures are the sim's true state."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from hal.sim.config import AmplifierConfig, FrictionConfig
from rip_daemon.config import CompensationConfig, IntegralConfig, load_config
from rip_daemon.control.design import zoh
from rip_daemon.control.observer_lqr import ObserverLqrController
from rip_daemon.robustness.margins import closed_loop_matrix
from rip_daemon.run.session import design_from_config
from rip_daemon.run.simulate import run_simulation
from tests.conftest import REPO, with_sim
from tests.test_integral_compensation import RIG, settle, with_controller

EXACT = CompensationConfig(deadband=0.65, coulomb=0.6)
WITH_OBSERVER = dataclasses.replace(EXACT, disturbance_pole=-60.0)


def test_the_observer_places_three_poles_and_finds_a_constant_input_disturbance(paper_config):
    d = design_from_config(with_controller(paper_config, compensation=WITH_OBSERVER))
    dob, period = d.disturbance, d.period_s
    expected = np.sort(np.exp(np.array([-22.0, -24.0, -60.0]) * period))
    assert np.allclose(np.sort(np.linalg.eigvals(dob.Phi).real), expected, rtol=1e-9)
    # the sampled linear plant (ZOH of A, B, built here), 0.4 V added at its input, kept upright
    # by the LQR on its true state plus random voltages the observer is told of
    ad, bd = zoh(d.A, d.B, period)
    k = d.K.ravel()
    x, eta = np.array([0.01, -0.02, 0.0, 0.0]), np.zeros(3)
    rng = np.random.default_rng(3)
    for _ in range(400):
        y = x[:2]
        estimate, truth = eta + dob.L_d @ y, x  # (alpha_dot, beta_dot, d) at this reading
        u = -float(k @ x) + rng.uniform(-1.0, 1.0)
        eta = dob.Phi @ eta + dob.Gamma_y @ y + dob.Gamma_u.ravel() * u
        x = ad @ x + bd.ravel() * (u + 0.4)
    assert estimate[2] == pytest.approx(0.4, abs=1e-9)
    assert estimate[:2] == pytest.approx(truth[2:], abs=1e-9)


def test_the_sampled_loop_check_covers_the_third_observer_state(paper_config):
    """By separation the loop's poles are the sampled state feedback's and the observer's (at the
    nominal plant that holds whether or not the law subtracts d: the next test sees that)."""
    d = design_from_config(with_controller(paper_config, compensation=WITH_OBSERVER))
    ad, bd = zoh(d.A, d.B, d.period_s)
    expected = np.concatenate([np.linalg.eigvals(ad - bd @ d.K), np.exp(np.array([-22.0, -24.0, -60.0]) * d.period_s)])
    assert d.discrete_closed_loop_poles.size == 7
    assert np.allclose(np.sort_complex(d.discrete_closed_loop_poles), np.sort_complex(expected), atol=1e-9)


@pytest.mark.parametrize("gain", [0.6, 1.7])
def test_the_margin_loop_moves_as_the_controller_does_off_nominal(paper_config, gain):
    """robustness's loop matrix with the plant getting `gain` times the voltage, against the real
    controller stepped on the sampled plant (ZOH built here): the same trajectory. Off the
    nominal gain the law's subtraction of d shows (separation no longer hides it)."""
    linear = CompensationConfig(disturbance_pole=-60.0)   # no feedforward: the law stays linear
    d = design_from_config(with_controller(paper_config, compensation=linear))
    ad, bd = zoh(d.A, d.B, d.period_s)
    c = ObserverLqrController(d, 1e9, linear)
    x = np.array([0.01, 0.02, -0.05, 0.1])
    c.reset(x[0], x[1])
    loop = closed_loop_matrix(d, gain)
    state = np.concatenate([x, [c._eta1, c._eta2, c._eta3]])  # the controller's own observer state
    for _ in range(60):
        u = c.step(x[0], x[1], 0.0)
        c.applied(u)
        x = ad @ x + bd.ravel() * gain * u
        state = loop @ state
        assert state[:4] == pytest.approx(x, abs=1e-12)


@pytest.mark.parametrize("integral", [None, IntegralConfig(10.0)])
def test_the_margins_are_taken_on_the_loop_that_runs(paper_config, integral):
    """robustness's sampled loop (rip_daemon/robustness/margins.py) at unit gain is the loop the
    design checked, with the disturbance observer in it."""
    d = design_from_config(with_controller(paper_config, compensation=WITH_OBSERVER, integral=integral))
    loop = closed_loop_matrix(d, 1.0)
    assert np.allclose(np.sort_complex(np.linalg.eigvals(loop)), np.sort_complex(d.discrete_closed_loop_poles),
                       atol=1e-9)


def test_a_constant_input_offset_is_cancelled(paper_config):
    """An amplifier offset is a constant input disturbance: the LQR alone leaves the arm off by
    about offset / |k1| (test_integral_compensation); with the disturbance observer it holds."""
    offset = with_sim(paper_config, amplifier=AmplifierConfig(offset=0.3))
    k1 = abs(design_from_config(paper_config).K.ravel()[0])
    observed = with_controller(offset, compensation=CompensationConfig(disturbance_pole=-60.0))
    assert settle(observed, 12.0) < 0.2 * 0.3 / k1


def test_on_the_frictional_rig_it_holds_and_forgives_a_wrong_feedforward(paper_config):
    rig = with_sim(paper_config, **RIG)
    assert settle(with_controller(rig, compensation=WITH_OBSERVER)) < 0.015
    # with only 75 % of the friction fed forward the feedforward alone hunts by about 0.09 rad
    short = dataclasses.replace(EXACT, coulomb=0.45)
    without = settle(with_controller(rig, compensation=short))
    with_it = settle(with_controller(rig, compensation=dataclasses.replace(short, disturbance_pole=-60.0)))
    assert with_it < 0.4 * without


def test_the_estimate_starts_at_zero_on_each_engagement(paper_config):
    d = design_from_config(with_controller(paper_config, compensation=WITH_OBSERVER))
    plain = design_from_config(with_controller(paper_config, compensation=EXACT))
    observed, feedforward_only = ObserverLqrController(d, 10.0, WITH_OBSERVER), ObserverLqrController(plain, 10.0, EXACT)
    for c in (observed, feedforward_only):
        c.reset(0.01, 0.02)
    # the first engaged tick: the same law, the estimate 0, so the same voltage
    assert observed.step(0.01, 0.02, 0.0) == feedforward_only.step(0.01, 0.02, 0.0)
    assert observed.disturbance_hat == 0.0
    # disengaged, the observer runs on (here against a pushed arm); re-engaging starts it at 0 again
    for _ in range(50):
        observed.step(0.01, 0.02, 0.0, enabled=False)
        observed.applied(0.0)
    observed.step(0.01, 0.02, 0.0)
    assert observed.disturbance_hat == 0.0


def test_off_and_unknown_estimates_take_nothing_off(paper_config):
    """Disengaged (0 V out), no estimate is taken off the output, so the swing observer, which
    adds it back, sees 0 V; an estimate that is not a number counts as 0, not as the limit."""
    d = design_from_config(with_controller(paper_config, compensation=WITH_OBSERVER))
    c = ObserverLqrController(d, 10.0, WITH_OBSERVER)
    c.reset(0.0, 0.0)
    c.step(0.0, 0.0, 0.0)
    c._eta3 += 0.4                        # as after balancing against a 0.4 V disturbance
    c.step(0.0, 0.0, 0.0)
    assert c.disturbance_hat == pytest.approx(0.4)
    assert c.step(0.0, 0.0, 0.0, enabled=False) == 0.0
    assert c.disturbance_hat == 0.0 and c.feedforward == 0.0
    c.step(0.0, 0.0, 0.0)                 # engaged again: started at 0
    c._eta3 = float("nan")
    u = c.step(0.0, 0.0, 0.0)
    assert c.disturbance_hat == 0.0 and abs(u) < 10.0


def test_the_friction_direction_turns_before_the_rate_estimate_does(paper_config):
    """An arm still moving at +0.05 rad/s under a law braking it hard will have reversed within
    half a period: the friction feedforward already points the new way."""
    d = design_from_config(with_controller(paper_config, compensation=EXACT))
    c = ObserverLqrController(d, 10.0, EXACT)
    c.reset(0.0, 0.0, alpha_dot=0.05)
    u = c.step(0.0, 0.0, r=0.6)    # the law: about -2.2 V, the arm's rate 0.05 - 0.1 half a period on
    assert c.alpha_dot_hat == pytest.approx(0.05) and u < -2.0
    assert c.feedforward == pytest.approx(-(0.6 + 0.65))
    c.switch_lead = 0.0            # from the estimate itself, the friction would still be taken as +
    c.reset(0.0, 0.0, alpha_dot=0.05)
    c.step(0.0, 0.0, r=0.6)
    assert c.feedforward == pytest.approx(0.6 - 0.65)


def test_bad_disturbance_poles_are_named():
    from tests.test_config_errors import base, config_error

    bad = base()
    bad["controller"]["compensation"] = {"disturbance_pole": 5}
    config_error(bad, "controller.compensation.disturbance_pole", "negative")
    given_l = base()
    given_l["controller"]["observer"] = {"L": [[17.7, 1.8], [6.2, 16.4]]}
    given_l["controller"]["compensation"] = {"disturbance_pole": -60}
    config_error(given_l, "controller.compensation.disturbance_pole", "observer.poles")
    held = base()
    held["controller"]["observer"]["discretisation"] = "zoh"
    held["controller"]["compensation"] = {"disturbance_pole": -60}
    config_error(held, "controller.compensation.disturbance_pole", "exact")


def test_a_pole_faster_than_the_loop_is_refused(paper_config):
    from rip_daemon.control.design import DesignError

    too_fast = with_controller(paper_config, compensation=CompensationConfig(disturbance_pole=-1e6))
    with pytest.raises(DesignError, match="faster than a 200 Hz loop"):
        design_from_config(too_fast)


def test_the_shipped_friction_config_holds_both_steps():
    result = run_simulation(load_config(REPO / "config" / "friction-sim.yaml"), duration=20.0)
    assert result["fault"] is None and not result["fell"]
    assert [s["reached"] for s in result["steps"]] == [True, True]
    assert max(s["final_abs_error"] for s in result["steps"]) < 0.02
