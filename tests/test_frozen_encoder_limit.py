"""The limit of any frozen-pendulum-encoder rule (benchmarks/frozen_encoder_bound.py): a freeze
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


def ticks(rec, at: float) -> tuple[int, int, int]:
    t = rec.t
    return (int(np.searchsorted(t, at - BRANCH_S - 1e-9)), int(np.searchsorted(t, at - 1e-9)),
            int(np.searchsorted(t, at + WINDOW_S - 1e-9)))


def test_a_working_encoder_with_a_small_voltage_disturbance_reads_what_the_frozen_one_did(paper):
    config, quantum, model = paper
    at = 15.05  # a freeze with the pendulum nearly at rest (docs/design.md)
    rec = bound.record(config, at, at + WINDOW_S + 0.05)
    start, freeze, end = ticks(rec, at)
    frozen_reading = rec.readings[freeze, 1]
    assert np.all(rec.readings[freeze:end + 1, 1] == frozen_reading)
    assert abs(rec.truth[end, 1] - frozen_reading) > 3 * quantum  # the real pendulum has gone on
    run = bound.legitimate_run(rec, start, end, model, quantum, 0.5, torque_allowed=False,
                               margin=bound.REPLAY_MARGIN)
    assert run is not None and run["voltage_V"] < 0.2 and run["torque_Nm"] == 0.0
    replayed = bound.replay(config, rec, run, start, end)
    # the daemon's loop on a working encoder, that voltage at the motor: every reading the same
    assert replayed == {"readings_that_differ": 0, "fault": None}


def test_the_programme_accepts_a_run_as_it_is_and_refuses_one_the_arm_gives_away(paper):
    config, quantum, model = paper
    at = 10.2  # the pendulum moving fast when its count freezes
    rec = bound.record(config, at, at + WINDOW_S + 0.05)
    start, freeze, end = ticks(rec, at)
    honest = bound.legitimate_run(rec, start, freeze - 1, model, quantum, 0.5, torque_allowed=False)
    assert honest is not None and honest["voltage_V"] == pytest.approx(0.0, abs=1e-9)  # itself, undisturbed
    assert bound.legitimate_run(rec, start, freeze + 20, model, quantum, 0.5, torque_allowed=False) is None
