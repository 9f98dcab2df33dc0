"""The breakaway probe (rip_daemon/safety/breakaway_probe.py): after both counts stood still for
limits.stuck_arm_probe while balancing on an arm that may stick, the voltage is ramped in the law's
direction until the arm moves; and it is what catches a frozen pendulum encoder on a stuck arm
within 0.5 s, at the motor (the sim's voltage), where watching alone took up to 1.2 s."""

from __future__ import annotations

import dataclasses

import pytest

from rip_daemon.config import load_config
from rip_daemon.run.clock import VirtualClock
from rip_daemon.run.session import build_session
from rip_daemon.safety.breakaway_probe import PROBE_LONGEST_S, RAMP_V_PER_S, BreakawayProbe
from rip_daemon.safety.faults import FaultKind, State
from rip_daemon.safety.supervisor import Supervisor
from tests.conftest import REPO
from tests.test_frozen_stuck_arm import HOLDS_AND_STEPS, RIGS, freeze_run, sticky_rig

T = 0.005
STEP = RAMP_V_PER_S * T


@pytest.fixture(scope="module")
def friction_config():
    return load_config(REPO / "config" / "friction-sim.yaml")


def still_ticks(probe: BreakawayProbe, n: int, u: float, irregular: bool = False) -> list[float]:
    """n ticks with both counts still and the law at `u`: what is written each tick."""
    out = []
    for _ in range(n):
        probe.observe(0.0, 0.0, irregular)
        out.append(probe.shape(u))
    return out


def test_the_ramp_starts_after_the_wait_from_the_deadband_and_rises_until_the_arm_moves() -> None:
    probe = BreakawayProbe(0.3, T, stuck_below_v=2.0, ceiling_v=4.0, start_v=0.65)
    written = still_ticks(probe, 60, -0.2)
    assert written[:59] == [-0.2] * 59  # 0.295 s: the law's own voltage
    assert written[59] == pytest.approx(-0.65) and probe.probes == 1  # from the deadband, the law's way
    assert still_ticks(probe, 3, -0.2) == pytest.approx([-0.65 - STEP, -0.65 - 2 * STEP, -0.65 - 3 * STEP])
    probe.observe(0.003, 0.0)  # the arm count changed: the law's voltage again, the wait anew
    assert probe.shape(-0.2) == -0.2
    assert still_ticks(probe, 59, -0.2) == [-0.2] * 59
    assert still_ticks(probe, 1, -0.2)[0] == pytest.approx(-0.65) and probe.probes == 2
    # a law already past the deadband is where the ramp starts
    probe = BreakawayProbe(0.3, T, stuck_below_v=2.0, ceiling_v=4.0, start_v=0.65)
    assert still_ticks(probe, 61, 1.1)[-2:] == pytest.approx([1.1, 1.1 + STEP])


def test_the_ramp_is_bounded_in_voltage_and_time_once_a_hold() -> None:
    probe = BreakawayProbe(0.3, T, stuck_below_v=2.0, ceiling_v=1.0, start_v=0.65)
    ramp = still_ticks(probe, 60 + 40, 0.5)[59:]
    longest = round(PROBE_LONGEST_S / T)
    assert max(ramp) == pytest.approx(1.0)  # the ceiling
    assert all(v > 0.5 for v in ramp[:longest]) and ramp[longest:] == [0.5] * (len(ramp) - longest)
    assert still_ticks(probe, 200, 0.5) == [0.5] * 200 and probe.probes == 1  # the arm that did not move is left
    # the law at or above the stuck voltage (the arm should move by itself), or at 0 V: no ramp
    for u in (2.0, -2.5, 0.0):
        probe = BreakawayProbe(0.3, T, stuck_below_v=2.0, ceiling_v=4.0, start_v=0.65)
        assert still_ticks(probe, 100, u) == [u] * 100 and probe.probes == 0


def test_a_law_that_turns_round_or_asks_for_nothing_or_a_held_reading_ends_the_ramp() -> None:
    for after in (-0.01, 0.0):  # the law's sign flips, or it asks for 0 V: its own voltage, the wait anew
        probe = BreakawayProbe(0.3, T, stuck_below_v=2.0, ceiling_v=4.0, start_v=0.65)
        assert still_ticks(probe, 61, 0.01)[-1] == pytest.approx(0.65 + STEP)
        assert still_ticks(probe, 1, after) == [after]
        assert still_ticks(probe, 59, 0.01) == [0.01] * 59 and probe.probes == 1
        assert still_ticks(probe, 1, 0.01) == pytest.approx([0.65]) and probe.probes == 2
    probe = BreakawayProbe(0.3, T, stuck_below_v=2.0, ceiling_v=4.0, start_v=0.65)
    assert still_ticks(probe, 61, 0.3)[-1] == pytest.approx(0.65 + STEP)
    assert still_ticks(probe, 1, 0.3, irregular=True) == [0.3]  # held or late: the wait starts again
    assert still_ticks(probe, 59, 0.3) == [0.3] * 59 and still_ticks(probe, 1, 0.3) == pytest.approx([0.65])


def test_the_supervisor_probes_only_while_balancing_on_an_arm_that_may_stick(friction_config) -> None:
    lim = friction_config.limits
    for may_stick, probe_s, expected in ((True, lim.stuck_arm_probe, True), (False, lim.stuck_arm_probe, False),
                                         (True, 0.0, False)):
        sup = Supervisor(dataclasses.replace(lim, stuck_arm_probe=probe_s), T, engage_at_once=True,
                         arm_may_stick=may_stick, arm_deadband=0.65)
        written, excess = [], []
        for k in range(80):
            sup.observe(k * T, 0.2, 0.0, 0.4)
            assert sup.state is State.BALANCING
            written.append(sup.output(k * T, 0.4))
            excess.append(sup.probe_excess)
        assert (max(written) > 0.4) is expected, (may_stick, probe_s)
        assert sup.stuck_arm_probes == int(expected)
        assert excess == pytest.approx([w - 0.4 for w in written])  # what the loop keeps from the observer


def test_no_ramp_while_swinging_up(friction_config) -> None:
    """A pendulum hanging still at the start of a swing-up with the arm stuck: the pump's voltage
    is written as it is (the probe is for a balanced pendulum's encoder)."""
    swing = load_config(REPO / "config" / "show-sim.yaml").controller.swing_up
    sup = Supervisor(friction_config.limits, T, engage_at_once=True, arm_may_stick=True, arm_deadband=0.65,
                     swing_up=swing)
    for k in range(90):  # 0.45 s: past the wait, short of the count rule's frozen_time
        sup.observe(k * T, 0.2, 3.1, 0.4)
        assert sup.state is State.SWINGING_UP
        assert sup.output(k * T, 0.4) == 0.4 and sup.probe_excess == 0.0
    assert sup.stuck_arm_probes == 0


# freeze moments on the frozen-stuck-arm tests' two rigs at which the arm stays stuck: found by a
# sweep of 0.5-4.5 s; watching alone faulted them after 0.79-1.21 s
STUCK_FREEZES = ((0, 1.55), (0, 4.45), (1, 1.55), (1, 3.75))


@pytest.mark.parametrize("rig_index,at", STUCK_FREEZES)
def test_a_freeze_on_a_stuck_arm_is_caught_within_half_a_second_by_the_probe(friction_config, rig_index, at) -> None:
    """With the shipped wait a ramp starts after the freeze, the fault comes within 0.5 s of it and
    the motor is at 0 V from that tick; with the probe off the same freeze is found only later
    than 0.5 s."""
    first, rows = freeze_run(friction_config, RIGS[rig_index], at, friction_config.limits.stuck_arm_probe)
    assert first is not None and first.kind is FaultKind.FROZEN_ENCODER, first
    assert at < first.t <= at + 0.5 + 1e-9, first.t - at
    assert all(v == 0.0 for t, v, _ in rows if t >= first.t - 1e-9)
    ramps = [n for t, _, n in rows if t <= first.t + 1e-9]
    assert ramps[-1] > next(n for t, _, n in rows if t >= at - 1e-9)  # a ramp after the freeze
    without, _ = freeze_run(friction_config, RIGS[rig_index], at, 0.0)
    assert without is not None and without.t > at + 0.5, None if without is None else without.t - at


def test_at_the_motor_each_ramp_stays_under_its_ceiling_and_within_its_time_and_the_observer_gets_the_law(
        friction_config) -> None:
    """5 s of holds and steps on the tests' two frictional rigs with working encoders: the ramps
    (the ticks the supervisor wrote more than the law) as the sim applied them are at most the
    ceiling and PROBE_LONGEST_S long, and what the controller's observer was given on them is the
    law's voltage, not the ramp's."""
    ceiling = min(2.0 * friction_config.limits.frozen_voltage, friction_config.limits.voltage)
    ramps = 0
    for rig in RIGS:
        s = build_session(sticky_rig(friction_config, *rig, steps=HOLDS_AND_STEPS), VirtualClock(),
                          engage_at_once=True)
        ctrl, sup, sim = s.loop.controller, s.loop.supervisor, s.loop.driver
        given: list[tuple[float, float, float]] = []  # what the observer got, the motor's voltage, the excess
        applied = ctrl.applied

        def recording(u: float, applied=applied) -> None:
            given.append((u, sim.output_voltage, sup.probe_excess))
            applied(u)

        ctrl.applied = recording
        s.run(5.0)
        assert sup.first is None, sup.first
        run = 0
        for u, motor, excess in given:
            if excess != 0.0:
                run += 1
                assert abs(motor) <= ceiling + 1e-9 and run <= round(PROBE_LONGEST_S / T)
                assert u == pytest.approx(motor - excess)  # the law's voltage: the motor's minus the ramp's
                assert abs(u) < abs(motor)
            else:
                run = 0
        ramps += sup.stuck_arm_probes
    assert ramps > 0


def test_simulate_counts_the_ramps(friction_config) -> None:
    """`simulate --json`'s stuck_arm_probes: ramps on the shipped frictional run, none with the
    probe off, none on a config without friction in its compensation."""
    from rip_daemon.run.simulate import run_simulation

    assert run_simulation(friction_config, duration=20.0)["stuck_arm_probes"] > 0
    off = dataclasses.replace(friction_config, limits=dataclasses.replace(friction_config.limits, stuck_arm_probe=0.0))
    assert run_simulation(off, duration=20.0)["stuck_arm_probes"] == 0
    paper = load_config(REPO / "config" / "paper-sim.yaml")
    assert run_simulation(paper, duration=10.0)["stuck_arm_probes"] == 0


def test_a_ramp_does_not_outlive_a_fall_and_the_ceiling_is_the_voltage_limit_when_lower(friction_config) -> None:
    """A fall in the middle of a ramp, then engaging again: 0 V at once, then the law's own voltage
    for the whole wait and the ramp anew after it. With limits.voltage under twice frozen_voltage
    the ramp stops at limits.voltage."""
    lim = dataclasses.replace(friction_config.limits, voltage=3.0, fall_holdoff=0.0, engage_hold=0.0)
    sup = Supervisor(lim, T, engage_at_once=True, arm_may_stick=True, arm_deadband=0.65)
    k = 0

    def tick(beta: float, u: float) -> float:
        nonlocal k
        sup.observe(k * T, 0.2, beta, u)
        k += 1
        return sup.output(k * T, u)

    wait = round(lim.stuck_arm_probe / T)
    written = [tick(0.0, 0.4) for _ in range(wait + 5)]
    assert written[:wait] == [0.4] * wait and sup.probe_excess > 0.0  # mid-ramp
    assert tick(0.45, 0.4) == 0.4 and tick(0.7, 0.4) == 0.0 and sup.state is State.FAULT  # a fall: 0 V
    for beta in (0.3, 0.0, 0.0):  # back up by hand, each tick a plausible move: engaged again
        tick(beta, 0.4)
    assert sup.state is State.BALANCING, sup.fault_reason
    # the wait from the engagement (the last tick above was its first still one)
    assert [tick(0.0, 0.4) for _ in range(wait - 2)] == [0.4] * (wait - 2)
    ramp = [tick(0.0, 0.4) for _ in range(20)]
    assert ramp[0] == pytest.approx(0.65) and max(ramp) == pytest.approx(3.0)  # limits.voltage, not 4 V


def test_the_rules_restart_ends_a_ramp(friction_config) -> None:
    """What the supervisor calls on engaging and on starting a swing-up ends a ramp and starts
    the wait anew (whatever state the last driving left it in)."""
    from rip_daemon.safety.frozen_rules import FrozenEncoderRules

    rules = FrozenEncoderRules(friction_config.limits, T, None, arm_may_stick=True, arm_deadband=0.65)
    wait = round(friction_config.limits.stuck_arm_probe / T)
    for k in range(wait + 3):
        rules.balancing(k * T, 0.2, 0.0, 0.0, 0.0, 0.4, False, "balancing")
        written = rules.shape(0.4)
    assert written > 0.65
    rules.restart(1.0)
    rules.balancing(1.0, 0.2, 0.0, 0.0, 0.0, 0.4, False, "balancing")
    assert rules.shape(0.4) == 0.4


def test_a_stall_after_a_ramp_tick_predicts_under_the_ramp_the_device_held(friction_config) -> None:
    """The loop gives the observer the law's voltage on a ramp tick, but the device holds the
    whole ramp through a host stall: the stall's prediction is told the excess."""
    s = build_session(sticky_rig(friction_config, *RIGS[0], steps=HOLDS_AND_STEPS), VirtualClock(),
                      engage_at_once=True)
    loop, sup, ctrl = s.loop, s.loop.supervisor, s.loop.controller
    seen: list[tuple] = []
    propagate = ctrl.propagate

    def recording(missed: int, **kw) -> None:
        seen.append((missed, kw))
        propagate(missed, **kw)

    ctrl.propagate = recording

    class StallOnARamp:
        excess = 0.0

        def poll(self, loop) -> None:
            if not self.excess and sup.probe_excess > 0.0:
                self.excess = loop._held_excess
                loop._propagate_stall(3)  # as the loop does on the first tick after a 3-period stall

    stall = StallOnARamp()
    loop.services.append(stall)
    s.run(5.0)
    assert stall.excess > 0.0 and seen[0] == (3, {"held_excess": stall.excess})
    assert all(kw == {} for _, kw in seen[1:])  # no other stall in the run
