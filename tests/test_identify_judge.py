"""`identify`'s judgement of its own model (model_fits) and the floor it judges against: a rig
whose effects the model has fits, one with an effect it lacks does not, and says why."""

from __future__ import annotations

import dataclasses
import json
import math
import random

import numpy as np
import pytest

from furuta import FurutaParameters
from hal import DriverContext, create_driver
from hal.sim.config import AmplifierConfig, FrictionConfig
from hal.sim.family import draw_rig
from rip_daemon.identify.experiment import Plan, run_experiments
from rip_daemon.identify.judge import reading_floor
from rip_daemon.identify.model import MAX_DELAY_TICKS, Effects
from rip_daemon.run.clock import VirtualClock
from rip_daemon.run.session import with_sim_driver
from tests.conftest import PAPER_SIM

pytestmark = pytest.mark.xdist_group("identify-judge")

Q = 2 * math.pi / 2048


def test_the_floor_is_a_counts_uniform_error_and_the_noise_at_rest():
    # 100 rows at rest (0 V, still), then the arm moving: the readings step by whole counts
    rows = [(0.005 * k, Q * round(0.3 * math.sin(0.01 * max(k - 100, 0)) / Q), math.pi, 0.0 if k < 100 else 1.0)
            for k in range(400)]
    floor = reading_floor([rows])
    assert floor.quantum == pytest.approx(Q) and floor.noise == 0.0
    assert floor.rms == pytest.approx(Q / math.sqrt(12))
    rng = random.Random(1)
    noisy = [(t, a + rng.gauss(0, 0.002), b + rng.gauss(0, 0.002), u) for t, a, b, u in rows]
    assert reading_floor([noisy]).noise == pytest.approx(0.002, rel=0.25)  # from the 100 rest rows


PERIOD = 0.005   # config/paper-sim.yaml's


def recorded(truth: FurutaParameters, rig: dict) -> list:
    """The shortened experiments on `rig` (the paper's config on the sim), as identify records them."""
    from rip_daemon.config import load_config

    config = load_config(PAPER_SIM)
    assert config.period_s == PERIOD
    clock = VirtualClock()
    settings = dataclasses.replace(with_sim_driver(config, initial_state=(0.0, math.pi, 0.0, 0.0)).driver.settings, **rig)
    driver = create_driver("sim", settings, DriverContext(clock=clock.now, voltage_limit=3.0, period_s=config.period_s))
    plan = Plan(swing_s=2.0, excite_s=4.0, resonance_rad_s=math.sqrt(1.5 * 9.8 / truth.pendulum_length))
    return run_experiments(driver, clock.sleep_until, clock.now, config.period_s, plan)


def judged(truth: FurutaParameters, rig: dict, effects: Effects):
    """The shortened experiments on `rig`, and a fit started at the truth (so what it ends at is the
    model's best, not a local minimum far off), with a small budget and no restarts (they start
    away from the truth)."""
    from rip_daemon.identify.fit import fit

    return fit([recorded(truth, rig)], truth, PERIOD, max_nfev=6, start=effects, restarts=())


def family_rig():
    rig = draw_rig(4, motor_known=True)
    f, a = rig.friction, rig.amplifier
    # the model's own view of the rig: the torque per commanded volt, the offset over the gain
    truth = dataclasses.replace(rig.plant, torque_constant=a.gain * rig.plant.torque_constant,
                                arm_friction=rig.plant.arm_friction + (1 - a.gain) * rig.plant.torque_constant
                                * rig.plant.back_emf_constant / rig.plant.armature_resistance)
    effects = Effects(arm_coulomb=f.arm_coulomb, arm_stiction=f.arm_stiction, stribeck_velocity=f.stribeck_velocity,
                      deadband=a.deadband, deadband_negative=a.deadband_negative, offset=a.offset / a.gain,
                      delay_ticks=float(rig.delay_ticks))
    return rig, truth, effects


def test_a_rig_of_the_family_fits():
    rig, truth, effects = family_rig()
    result = judged(truth, rig.sim_fields(), effects)
    assert result.model_fits.value is True, result.model_fits.reason
    assert result.residual_rms["held_out"] < 2.5 * result.residual_rms["floor"]


@pytest.mark.parametrize("lacking", [
    {"friction_pendulum": 0.0004},   # dry friction on the pendulum: the model has none
    {"delay_ticks": 7},              # a delay far beyond the fit's 3 periods
])
def test_a_rig_with_an_effect_the_model_lacks_does_not_fit(lacking):
    rig, truth, effects = family_rig()
    fields = rig.sim_fields()
    if "friction_pendulum" in lacking:
        fields["friction"] = dataclasses.replace(rig.friction, pendulum_coulomb=lacking["friction_pendulum"])
    else:
        fields["delay_ticks"] = lacking["delay_ticks"]
        effects = dataclasses.replace(effects, delay_ticks=MAX_DELAY_TICKS)
    result = judged(truth, fields, effects)
    reason = result.model_fits.reason
    assert result.model_fits.value is False and ("does not describe" in reason or "bound" in reason), reason
    # and commission stops on that judgement, as identify's --json gives it (exit 5, before any design)
    from rip_daemon.commission.command import NotTuned, require_model_fits
    from rip_daemon.identify.fit import describe

    with pytest.raises(NotTuned, match="the model does not fit this rig"):
        require_model_fits(json.loads(json.dumps(describe(result))))


def test_a_fit_that_ends_short_starts_again_and_keeps_the_lowest_residual():
    """least_squares is local: a fit that ends above RESTART_ABOVE floors (here started far off, no
    deadband and 2.5 periods of delay, on a rig with 0.5 V and one period) runs again from each
    restart, keeps the lowest fitted residual (here the restart's, not the first), and everything it
    reports (plant, intervals, joint, held-out residual) is that start's own fit; a fit that ends
    near the floor is not rerun."""
    from rip_daemon.identify.fit import RESTART_ABOVE, fit

    rig, truth, effects = family_rig()
    rows = recorded(truth, rig.sim_fields())
    far = dataclasses.replace(effects, deadband=0.0, deadband_negative=0.0, delay_ticks=2.5)
    restart = (effects.deadband, effects.delay_ticks)
    result = fit([rows], truth, PERIOD, max_nfev=3, start=far, restarts=(restart,))
    first, again = result.starts
    assert first["fit_rms"] > RESTART_ABOVE * result.residual_rms["floor"] and not first["chosen"]
    assert (again["deadband"], again["delay_ticks"]) == restart and again["chosen"]
    assert again["fit_rms"] < first["fit_rms"] and result.residual_rms["fit"] == again["fit_rms"]
    assert result.evaluations == first["evaluations"] + again["evaluations"]
    # the restart's start alone: it ends near the floor, so its own restart (the far one) never runs
    alone = fit([rows], truth, PERIOD, max_nfev=3, start=dataclasses.replace(
        far, deadband=restart[0], deadband_negative=restart[0], delay_ticks=restart[1]), restarts=((0.0, 2.5),))
    assert alone.residual_rms["fit"] <= RESTART_ABOVE * alone.residual_rms["floor"]
    assert len(alone.starts) == 1 and alone.starts[0]["chosen"]
    assert result.plant == alone.plant and result.effects == alone.effects
    assert result.confidence == alone.confidence and result.residual_rms == alone.residual_rms
    assert np.array_equal(result.joint.mean, alone.joint.mean) and result.model_fits == alone.model_fits
