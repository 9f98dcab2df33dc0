"""`identify`'s experiments through the real RoboClaw driver (pyserial on a pseudo-terminal) to
the emulated device: the duty on the wire, not the recorded rows, shows the motor stopped."""

from __future__ import annotations

import math

import pytest

from hal.sim.config import SimConfig
from rip_daemon.identify.experiment import ExperimentStopped, Plan, run_experiments
from rip_daemon.identify.fit import fit
from tests.test_roboclaw_driver import make_rig  # noqa: F401  (the fixture)

HANGING = (0.0, math.pi, 0.0, 0.0)


def test_the_experiments_run_through_the_roboclaw_and_end_at_duty_0(make_rig):  # noqa: F811
    rig = make_rig(sim=SimConfig(initial_state=HANGING))
    driver = rig.driver()
    plan = Plan(swing_s=1.5, excite_s=4.0, resonance_rad_s=math.sqrt(1.5 * 9.8 / rig.config.plant.pendulum_length))
    rows = run_experiments(driver, rig.clock.sleep_until, rig.clock.now, rig.config.period_s, plan)
    assert len(rows) > 1000 and max(abs(r[3]) for r in rows) <= 3.0 + 12.0 / 32767  # one duty step over, from rounding
    assert any(abs(r[3]) > 1.0 for r in rows)               # it really drove the motor
    assert rig.emulator.duty == 0 and rig.emulator.last_duty_command == 0  # the wire's last word
    result = fit([rows], rig.config.plant, rig.config.period_s)  # the emulator's plant is the config's
    assert result.plant.pendulum_length == pytest.approx(rig.config.plant.pendulum_length, rel=0.03)
    assert result.residual_rms["fit"] < 0.01


def test_the_arm_limit_stops_the_roboclaw_at_once(make_rig):  # noqa: F811
    rig = make_rig(sim=SimConfig(initial_state=HANGING))
    with pytest.raises(ExperimentStopped, match="arm passed"):
        run_experiments(rig.driver(), rig.clock.sleep_until, rig.clock.now, rig.config.period_s,
                        Plan(arm_limit=0.02))
    assert rig.emulator.duty == 0 and rig.emulator.last_duty_command == 0
