"""The limit of any frozen-pendulum-encoder rule (benchmarks/frozen_encoder_bound.py): freezes
whose readings a working encoder on a lightly disturbed rig also gives, through the daemon's own
loop on the sim, and one that no such run explains."""

from __future__ import annotations

import math
import sys

import numpy as np
import pytest

from rip_daemon.config import load_config
from rip_daemon.run.session import with_sim_driver
from tests.conftest import REPO

sys.path.insert(0, str(REPO / "benchmarks"))
import frozen_encoder_bound as bound  # noqa: E402

WINDOW_S = 0.3
BRANCH_S = 0.5


@pytest.fixture(scope="module")
def paper():
    config = with_sim_driver(load_config(REPO / "config" / "paper-sim.yaml"))
    sim = config.driver.settings
    quantum = 2.0 * math.pi / sim.encoder_counts_per_rev
    return config, quantum, bound.sampled_model(sim.plant, config.period_s, sim.substeps)


def frozen_run(config, at: float):
    rec = bound.record(config, at, at + WINDOW_S + 0.05)
    return rec, bound.window_ticks(rec, at, BRANCH_S, WINDOW_S)


def test_a_working_encoder_with_a_small_voltage_disturbance_reads_what_the_frozen_one_did(paper):
    config, quantum, model = paper
    rec, ticks = frozen_run(config, 15.05)  # a freeze with the pendulum nearly at rest (docs/design.md)
    frozen_reading = rec.readings[ticks.freeze, 1]
    assert np.all(rec.readings[ticks.freeze:ticks.end + 1, 1] == frozen_reading)
    assert abs(rec.truth[ticks.end, 1] - frozen_reading) > 3 * quantum  # the real pendulum has gone on
    run = bound.legitimate_run(rec, ticks.start, ticks.end, model, quantum, 0.5, torque_allowed=False)
    assert run is not None and run["voltage_V"] < 0.2 and run["torque_Nm"] == 0.0
    # the daemon's loop on a working encoder, that voltage at the motor: every reading and every
    # voltage the controller wrote the same as in the frozen run
    assert bound.replay(config, rec, run, ticks.start, ticks.end) == {"readings_that_differ": 0,
                                                                       "voltages_that_differ": 0}
    # the bound holds: below the voltage that run needs, none exists
    assert bound.legitimate_run(rec, ticks.start, ticks.end, model, quantum, 0.5 * run["voltage_V"],
                                torque_allowed=False) is None


def test_a_small_torque_on_the_pendulum_hides_a_freeze_the_voltage_alone_cannot(paper):
    config, quantum, model = paper
    rec, ticks = frozen_run(config, 7.7)
    assert bound.legitimate_run(rec, ticks.start, ticks.end, model, quantum, 0.5, torque_allowed=False) is None
    run = bound.legitimate_run(rec, ticks.start, ticks.end, model, quantum, 0.5, torque_allowed=True)
    one_count = bound.gravity_per_count(config.driver.settings.plant, quantum)
    assert run is not None and 0.0 < run["torque_Nm"] < one_count and run["voltage_V"] <= 0.5 + 1e-9
    assert bound.replay(config, rec, run, ticks.start, ticks.end) == {"readings_that_differ": 0,
                                                                       "voltages_that_differ": 0}


def test_the_programme_accepts_a_run_as_it_is_and_refuses_one_the_arm_gives_away(paper):
    config, quantum, model = paper
    rec, ticks = frozen_run(config, 10.2)  # the pendulum moving fast when its count freezes
    honest = bound.legitimate_run(rec, ticks.start, ticks.freeze - 1, model, quantum, 0.5,
                                  torque_allowed=False, margin=0.0)
    assert honest is not None and honest["voltage_V"] == pytest.approx(0.0, abs=1e-9)  # itself, undisturbed
    assert bound.legitimate_run(rec, ticks.start, ticks.freeze + 20, model, quantum, 0.5,
                                torque_allowed=False, margin=0.0) is None
