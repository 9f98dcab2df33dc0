"""`identify`'s judgement of its own model (model_fits) and the floor it judges against: a rig
whose effects the model has fits, one with an effect it lacks does not, and says why."""

from __future__ import annotations

import dataclasses
import json
import math
import random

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


def judged(truth: FurutaParameters, rig: dict, effects: Effects, restarts=()):
    """The shortened experiments on `rig`, and a fit started at the truth (so what it ends at is the
    model's best, not a local minimum far off), with a small budget and no restarts (they start
    away from the truth)."""
    from rip_daemon.config import load_config
    from rip_daemon.identify.fit import fit

    config = load_config(PAPER_SIM)
    clock = VirtualClock()
    settings = dataclasses.replace(with_sim_driver(config, initial_state=(0.0, math.pi, 0.0, 0.0)).driver.settings, **rig)
    driver = create_driver("sim", settings, DriverContext(clock=clock.now, voltage_limit=3.0, period_s=config.period_s))
    plan = Plan(swing_s=2.0, excite_s=4.0, resonance_rad_s=math.sqrt(1.5 * 9.8 / truth.pendulum_length))
    rows = run_experiments(driver, clock.sleep_until, clock.now, config.period_s, plan)
    return fit([rows], truth, config.period_s, max_nfev=6, start=effects, restarts=restarts)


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
    """least_squares is local: a fit ending above RESTART_ABOVE floors (here: a rig with pendulum dry
    friction, which the model lacks) runs again from each restart, says so in `starts`, and keeps
    the lowest fitted residual; one that ends near the floor (the family rig) is not rerun."""
    from rip_daemon.identify.fit import RESTART_ABOVE

    rig, truth, effects = family_rig()
    fields = dict(rig.sim_fields(), friction=dataclasses.replace(rig.friction, pendulum_coulomb=0.0004))
    result = judged(truth, fields, effects, restarts=((1.0, 0.3), (0.3, 1.0)))
    starts = result.starts
    assert [(s["deadband"], s["delay_ticks"]) for s in starts[1:]] == [(1.0, 0.3), (0.3, 1.0)]
    assert starts[0]["fit_rms"] > RESTART_ABOVE * result.residual_rms["floor"]
    chosen = [s for s in starts if s["chosen"]]
    assert len(chosen) == 1 and chosen[0]["fit_rms"] == min(s["fit_rms"] for s in starts)
    assert result.residual_rms["fit"] == chosen[0]["fit_rms"]
    assert result.evaluations == sum(s["evaluations"] for s in starts)
    fits = judged(truth, rig.sim_fields(), effects, restarts=((1.0, 0.3),))
    assert fits.residual_rms["fit"] <= RESTART_ABOVE * fits.residual_rms["floor"]
    assert len(fits.starts) == 1 and fits.starts[0]["chosen"]
