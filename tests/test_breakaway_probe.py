"""The breakaway probe (rip_daemon/safety/breakaway_probe.py): after both counts stood still for
limits.stuck_arm_probe while balancing on an arm that may stick, the voltage is ramped in the law's
direction until the arm moves; and it is what catches a frozen pendulum encoder on a stuck arm
within 0.5 s, at the motor (the sim's voltage), where watching alone took up to 1.2 s."""

from __future__ import annotations

import dataclasses

import pytest

from hal.sim.config import FaultConfig
from rip_daemon.config import load_config
from rip_daemon.run.clock import VirtualClock
from rip_daemon.run.session import build_session
from rip_daemon.safety.breakaway_probe import PROBE_LONGEST_S, RAMP_V_PER_S, BreakawayProbe
from rip_daemon.safety.faults import FaultKind, State
from rip_daemon.safety.supervisor import Supervisor
from tests.conftest import REPO
from tests.test_frozen_stuck_arm import HOLDS_AND_STEPS, RIGS, sticky_rig

T = 0.005
STEP = RAMP_V_PER_S * T


@pytest.fixture(scope="module")
def friction_config():
    return load_config(REPO / "config" / "friction-sim.yaml")


def still_ticks(probe: BreakawayProbe, n: int, u: float) -> list[float]:
    """n ticks with both counts still and the law at `u`: what is written each tick."""
    out = []
    for _ in range(n):
        probe.observe(0.0, 0.0)
        out.append(probe.shape(u))
    return out


def test_the_ramp_starts_after_the_wait_rises_in_the_laws_direction_and_stops_when_the_arm_moves() -> None:
    probe = BreakawayProbe(0.3, T, stuck_below_v=2.0, ceiling_v=4.0)
    written = still_ticks(probe, 60, -0.4)
    assert written[:59] == [-0.4] * 59  # 0.295 s: the law's own voltage
    assert written[59] == pytest.approx(-0.4 - STEP) and probe.probes == 1
    written = still_ticks(probe, 3, -0.4)
    assert written == pytest.approx([-0.4 - 2 * STEP, -0.4 - 3 * STEP, -0.4 - 4 * STEP])
    probe.observe(0.003, 0.0)  # the arm count changed: the law's voltage again, the wait anew
    assert probe.shape(-0.4) == -0.4
    assert still_ticks(probe, 59, -0.4) == [-0.4] * 59
    assert still_ticks(probe, 1, -0.4)[0] == pytest.approx(-0.4 - STEP) and probe.probes == 2


def test_the_ramp_is_bounded_in_voltage_and_time_and_needs_a_law_under_the_stuck_voltage() -> None:
    probe = BreakawayProbe(0.3, T, stuck_below_v=2.0, ceiling_v=1.0)
    written = still_ticks(probe, 60 + 40, 0.5)
    ramp = written[59:]
    longest = round(PROBE_LONGEST_S / T)
    assert max(ramp) == pytest.approx(1.0)  # the ceiling
    assert all(v > 0.5 for v in ramp[:longest]) and ramp[longest:] == [0.5] * (len(ramp) - longest)
    assert probe.probes == 1  # an arm that did not move is left until a count changes
    # the law at or above the stuck voltage (the arm should move by itself), or at 0 V: no ramp
    for u in (2.0, -2.5, 0.0):
        probe = BreakawayProbe(0.3, T, stuck_below_v=2.0, ceiling_v=4.0)
        assert still_ticks(probe, 100, u) == [u] * 100 and probe.probes == 0


def test_the_supervisor_probes_only_while_balancing_on_an_arm_that_may_stick(friction_config) -> None:
    lim = friction_config.limits
    for may_stick, probe_s, expected in ((True, lim.stuck_arm_probe, True), (False, lim.stuck_arm_probe, False),
                                         (True, 0.0, False)):
        sup = Supervisor(dataclasses.replace(lim, stuck_arm_probe=probe_s), T, engage_at_once=True,
                         arm_may_stick=may_stick)
        written = []
        for k in range(80):
            sup.observe(k * T, 0.2, 0.0, 0.4)
            assert sup.state is State.BALANCING
            written.append(sup.output(k * T, 0.4))
        assert (max(written) > 0.4) is expected, (may_stick, probe_s)
        assert sup.stuck_arm_probes == int(expected)


# freeze moments on the frozen-stuck-arm tests' two rigs at which the arm stays stuck: found by a
# sweep of 0.5-4.5 s; watching alone faulted them after 0.79-1.21 s
STUCK_FREEZES = ((0, 1.55), (0, 4.45), (1, 1.55), (1, 3.75))


def freeze_run(config, rig: tuple, at: float, probe_s: float):
    """The pendulum count frozen at `at` on `rig`: the first fault and the sim's voltage each tick."""
    cfg = sticky_rig(config, *rig, steps=HOLDS_AND_STEPS)
    sim = dataclasses.replace(cfg.driver.settings, faults=(FaultConfig(at=at, kind="frozen_pendulum_encoder"),))
    cfg = dataclasses.replace(cfg, limits=dataclasses.replace(cfg.limits, stuck_arm_probe=probe_s),
                              driver=dataclasses.replace(cfg.driver, sections={"sim": sim}))
    rows: list[tuple[float, float]] = []

    class Motor:
        def poll(self, loop) -> None:
            rows.append((loop.t, loop.driver.applied_voltage))

    s = build_session(cfg, VirtualClock(), engage_at_once=True, services=[Motor()])
    s.run(at + 1.5)
    return s.loop.supervisor.first, rows


@pytest.mark.parametrize("rig_index,at", STUCK_FREEZES)
def test_a_freeze_on_a_stuck_arm_is_caught_within_half_a_second_by_the_probe(friction_config, rig_index, at) -> None:
    """With the shipped wait the fault comes within 0.5 s of the freeze and the motor is at 0 V
    from that tick; with the probe off the same freeze is found only later than 0.5 s."""
    first, rows = freeze_run(friction_config, RIGS[rig_index], at, friction_config.limits.stuck_arm_probe)
    assert first is not None and first.kind is FaultKind.FROZEN_ENCODER, first
    assert at < first.t <= at + 0.5 + 1e-9, first.t - at
    assert all(v == 0.0 for t, v in rows if t >= first.t - 1e-9)
    without, _ = freeze_run(friction_config, RIGS[rig_index], at, 0.0)
    assert without is not None and without.t > at + 0.5, None if without is None else without.t - at


def test_simulate_counts_the_ramps(friction_config) -> None:
    """`simulate --json`'s stuck_arm_probes: ramps on the shipped frictional run, none with the
    probe off, none on a config without friction in its compensation."""
    from rip_daemon.run.simulate import run_simulation

    assert run_simulation(friction_config, duration=20.0)["stuck_arm_probes"] > 0
    off = dataclasses.replace(friction_config, limits=dataclasses.replace(friction_config.limits, stuck_arm_probe=0.0))
    assert run_simulation(off, duration=20.0)["stuck_arm_probes"] == 0
    paper = load_config(REPO / "config" / "paper-sim.yaml")
    assert run_simulation(paper, duration=10.0)["stuck_arm_probes"] == 0
