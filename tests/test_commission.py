"""`rip-daemon commission`: signs and zeros judged against the model (through the sim, the RoboClaw
emulator's wire and the QNET test server's AO), the whole command on a mismatched simulated rig,
a config written whole and never over a file, and an interrupted run that writes nothing."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import yaml

from hal import DriverContext, create_driver
from hal.sim.config import SimConfig
from rip_daemon.commission.output import write_new
from rip_daemon.commission.signs import SignsWrong, check_signs, nominal_response, sign_keys
from rip_daemon.config import load_config, parse_config
from rip_daemon.run.clock import VirtualClock
from tests.roboclaw_rig import make_rig  # noqa: F401  (the fixture)

REPO = Path(__file__).resolve().parent.parent
HANGING = (0.0, math.pi, 0.0, 0.0)
PERIOD = 0.005


RIG_CONFIG = textwrap.dedent("""\
    plant:   # Table 1: all the config knows
      {arm_mass: 0.095, pendulum_mass: 0.024, arm_length: 0.085, pendulum_length: 0.129, arm_friction: 0.0015,
       pendulum_damping: 0.00005, torque_constant: 0.042, back_emf_constant: 0.042, armature_resistance: 8.4,
       gravity: 9.8}
    controller:
      lqr: {Q: [15, 1, 0.1, 0.1], R: 1}
      observer: {poles: [-22, -24]}
      swing_up: {energy_gain: 40, max_acceleration: 4, arm_gain: 10, energy_margin: 0.05, catch_angle: 0.4}
    limits: {voltage: 10, pendulum_angle: 0.6, arm_angle: 7.5, engage_angle: 0.1}
    driver:
      kind: sim
      sim:
        plant: {arm_mass: 0.1, pendulum_mass: 0.024, arm_length: 0.088, pendulum_length: 0.135, arm_friction: 0.0016,
                pendulum_damping: 0.00005, torque_constant: 0.04, back_emf_constant: 0.042, armature_resistance: 8.4,
                gravity: 9.8}
        friction: {arm_coulomb: 0.003}
        amplifier: {deadband: 0.65}
        delay_ticks: 1
    telemetry: {path: null}
    """)


def sim_driver(**changes: object):
    clock = VirtualClock()
    settings = SimConfig(initial_state=HANGING, **changes)  # type: ignore[arg-type]
    driver = create_driver("sim", settings, DriverContext(clock=clock.now, voltage_limit=3.0, period_s=PERIOD))
    return driver, clock


def table1():
    return load_config(REPO / "config" / "paper-sim.yaml").plant


def test_a_right_rig_passes_the_sign_check_and_ends_at_0_v() -> None:
    driver, clock = sim_driver()
    check = check_signs(driver, clock.sleep_until, clock.now, PERIOD, 3.0, nominal_response(table1(), PERIOD),
                        sign_keys("sim"))
    assert check.arm_correlation > 0.9 and check.pendulum_correlation > 0.9 and abs(check.hanging_rad) < 0.01
    assert driver.applied_voltage == 0.0 and max(abs(r[3]) for r in check.rows) == 3.0


@pytest.mark.parametrize("flip, key", [((-1, 1), "motor_sign"), ((1, -1), "pendulum_sign")])
def test_a_reversed_sign_is_named_and_the_motor_stops(flip: tuple[int, int], key: str) -> None:
    """The model's response flipped stands for a rig wired the other way round (the sim has no sign keys)."""
    driver, clock = sim_driver()
    model = nominal_response(table1(), PERIOD)
    with pytest.raises(SignsWrong, match=key) as info:
        check_signs(driver, clock.sleep_until, clock.now, PERIOD, 3.0, lambda v: model(v) * np.array(flip),
                    sign_keys("roboclaw"))
    assert "0 V" in str(info.value) and driver.applied_voltage == 0.0


def test_a_wrong_pendulum_zero_stops_before_anything_is_driven() -> None:
    driver, clock = sim_driver(pendulum_offset=1.0)
    with pytest.raises(SignsWrong, match=r"driver\.sim\.pendulum_offset"):
        check_signs(driver, clock.sleep_until, clock.now, PERIOD, 3.0, nominal_response(table1(), PERIOD),
                    sign_keys("sim"))
    assert driver.applied_voltage == 0.0 and driver.output_voltage == 0.0


def test_the_roboclaw_motor_sign_is_caught_on_the_wire(make_rig) -> None:  # noqa: F811
    rig = make_rig(sim=SimConfig(initial_state=HANGING), read_budget=100.0, motor_sign=-1)  # the rig's is +1
    with pytest.raises(SignsWrong, match=r"driver\.roboclaw\.motor_sign"):
        check_signs(rig.driver(), rig.clock.sleep_until, rig.clock.now, rig.config.period_s, 3.0,
                    nominal_response(rig.config.plant, rig.config.period_s), sign_keys("roboclaw"))
    assert rig.emulator.duty == 0 and rig.emulator.last_duty_command == 0


def test_the_roboclaw_with_its_signs_right_passes(make_rig) -> None:  # noqa: F811
    rig = make_rig(sim=SimConfig(initial_state=HANGING), read_budget=100.0)
    check = check_signs(rig.driver(), rig.clock.sleep_until, rig.clock.now, rig.config.period_s, 3.0,
                        nominal_response(rig.config.plant, rig.config.period_s), sign_keys("roboclaw"))
    assert check.arm_correlation > 0.8 and check.pendulum_correlation > 0.8
    assert rig.emulator.duty == 0 and rig.emulator.last_duty_command == 0


def test_a_reply_that_does_not_come_during_the_pulse_does_not_stop_the_sign_check(make_rig) -> None:  # noqa: F811
    """One encoder reply missing mid-pulse (a late RoboClaw reply on a loaded host): the held
    reading stands in for that tick and the verdict, on the whole response, is the same."""
    from tests.roboclaw_emulator import ENCODER_READS

    rig = make_rig(sim=SimConfig(initial_state=HANGING))
    muted_at = int(round(0.6 / rig.config.period_s))   # in the pulse, after the 0.5 s rest

    def sleep(t: float) -> None:
        rig.clock.sleep_until(t)
        k = int(round(t / rig.config.period_s))
        if k == muted_at:
            rig.emulator.stop_answering(ENCODER_READS)
        elif k == muted_at + 1:
            rig.emulator.resume()

    check = check_signs(rig.driver(), sleep, rig.clock.now, rig.config.period_s, 3.0,
                        nominal_response(rig.config.plant, rig.config.period_s), sign_keys("roboclaw"))
    assert check.arm_correlation > 0.8 and check.pendulum_correlation > 0.8
    assert rig.emulator.duty == 0 and rig.emulator.last_duty_command == 0


def test_the_qnet_sign_check_runs_through_the_grpc_server_and_ends_at_0_v() -> None:
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from test_identify_qnet import RIG, WIRING, motor_ao
    from nidaqmx_grpc_server import FakeDevice, NidaqmxTestServer, QnetRig
    from test_qnet_driver import Bench, qnet_driver

    clock = VirtualClock()
    rig = QnetRig(clock.now, plant=RIG, wiring=WIRING, state=HANGING, raise_to=None)
    server = NidaqmxTestServer(rig, FakeDevice())
    server.start()
    try:
        bench = Bench(clock, rig, server)
        check = check_signs(qnet_driver(bench), clock.sleep_until, clock.now, PERIOD, 3.0,
                            nominal_response(table1(), PERIOD), sign_keys("qnet"))
        assert check.arm_correlation > 0.8 and check.pendulum_correlation > 0.8   # Table 1's model, RIG's rig
        writes = motor_ao(bench)
        assert max(abs(v) for v in writes) > 1.0 and writes[-1] == 0.0 and server.ao_value() == 0.0
    finally:
        server.stop()


def test_a_config_is_written_whole_and_never_over_a_file(tmp_path: Path) -> None:
    target = tmp_path / "tuned.yaml"
    write_new(str(target), "a: 1\n")
    with pytest.raises(FileExistsError):
        write_new(str(target), "a: 2\n")
    assert target.read_text() == "a: 1\n" and sorted(p.name for p in tmp_path.iterdir()) == ["tuned.yaml"]


def _commission(tmp_path: Path, *extra: str, config_text: str = RIG_CONFIG, **popen: object):
    config = tmp_path / "rig.yaml"
    config.write_text(config_text)
    cmd = [sys.executable, "-m", "rip_daemon", "commission", "--config", str(config), "-o", str(tmp_path / "tuned.yaml"),
           "--samples", "10", "--workers", "1", *extra]   # in process: a pool costs more than 10 samples
    return cmd


def test_commission_tunes_a_mismatched_rig_and_the_result_loads(tmp_path: Path) -> None:
    """The whole command on the lockstep sim: a rig 3-6 % off the config's Table 1, with friction,
    a deadband and readings one tick late that the config does not know (the delay becomes the
    design's controller.input_delay_s). The tuned config carries the identified plant (nearer
    the rig than Table 1), the compensation, the header, and its verification balanced."""
    report = tmp_path / "report"
    done = subprocess.run(_commission(tmp_path, "--json", "--report", str(report)), capture_output=True, text=True,
                          cwd=REPO, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    result = json.loads(done.stdout)
    tuned_path = tmp_path / "tuned.yaml"
    text = tuned_path.read_text()
    assert text.startswith("# tuned by rip-daemon commission on ") and "# robustness: 10/10" in text
    tuned = parse_config(text)
    rig = yaml.safe_load(RIG_CONFIG)["driver"]["sim"]["plant"]
    for name in ("pendulum_length", "arm_length"):
        assert abs(getattr(tuned.plant, name) / rig[name] - 1) < abs(table1().__dict__[name] / rig[name] - 1)
    comp = tuned.controller.compensation
    assert comp is not None and comp.deadband > 0.3
    # the shipped frictional law's learning and rest threshold, no integral (the input set none)
    assert (comp.disturbance_pole, comp.adapt_rate, comp.rest_threshold) == (-60.0, 3.0, 0.4)
    assert tuned.controller.integral is None
    assert "commission 3/6: default: controller.compensation.adapt_rate: 3 1/s" in done.stderr  # said, not only written
    assert tuned.controller.input_delay_s == pytest.approx(PERIOD, rel=0.2)   # the rig reads one tick late
    assert tuned.driver.kind == "sim" and tuned.limits.voltage == 10
    v = result["verify"]
    assert v["passed"] and v["swing_up_s"] < 5.0 and v["hold_error_rad"] < 0.05 and v["max_abs_beta_rad"] < 0.3
    assert result["check"]["fraction"] >= 0.98 and "commission 6/6" in done.stderr
    assert result["check"]["drawn_from"] == "covariance" and result["identified"]["covariance"] is not None
    assert "identify: fitting the model" in done.stderr   # said before the fit's silent minute
    assert 30 < result["rig_time_s"] < 120     # the rig's own time: experiments and verification, not the host's
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report", "rig.yaml", "tuned.yaml"]   # no temporary left
    assert sorted(p.name for p in report.iterdir()) == ["commission.md", "identification.png", "robustness.png",
                                                         "verification.png"]
    assert "Verdict: passed." in (report / "commission.md").read_text()


def test_the_compensation_keeps_the_input_s_settings_and_states_each_default() -> None:
    """Beside the identified amplitudes: the input's learning rate, rest threshold, band and
    integral when it gives them; otherwise the shipped frictional law's, each said."""
    from rip_daemon.commission.tuning import controller_block

    identified = {"compensation": {"deadband": 0.61, "coulomb": 0.55}}
    plant = table1()
    block, stated = controller_block({}, identified, plant, 10.0, False)
    assert block["compensation"] == {"deadband": 0.61, "coulomb": 0.55, "disturbance_pole": -60.0,
                                     "adapt_rate": 3.0, "rest_threshold": 0.4}
    assert "integral" not in block
    assert sum("controller.compensation." in line for line in stated) == 3
    given = {"controller": {"compensation": {"deadband": 0.9, "coulomb": 0.1, "adapt_rate": 1.0,
                                             "rest_threshold": 0.2, "band": 0.05},
                            "integral": {"weight": 5.0}}}
    block, stated = controller_block(given, identified, plant, 10.0, False)
    assert block["compensation"] == {"deadband": 0.61, "coulomb": 0.55, "disturbance_pole": -60.0,
                                     "adapt_rate": 1.0, "rest_threshold": 0.2, "band": 0.05}
    assert block["integral"] == {"weight": 5.0}
    assert [line for line in stated if "compensation" in line] == [
        "controller.compensation.disturbance_pole: -60 1/s, config/friction-sim.yaml's (the input gave none)"]
    # an explicit null is the input's choice (fixed amplitudes, no disturbance observer), kept
    fixed = {"controller": {"compensation": {"disturbance_pole": None}}}
    block, stated = controller_block(fixed, identified, plant, 10.0, False)
    assert block["compensation"]["disturbance_pole"] is None and block["compensation"]["adapt_rate"] is None
    assert block["compensation"]["rest_threshold"] == 0.4
    parse_config(yaml.safe_dump({**yaml.safe_load(RIG_CONFIG), "controller": {**block, "lqr": {"Q": [15, 1, 0.1, 0.1], "R": 1}}}))


def test_an_existing_output_is_refused_before_anything_moves(tmp_path: Path) -> None:
    (tmp_path / "tuned.yaml").write_text("mine\n")
    done = subprocess.run(_commission(tmp_path), capture_output=True, text=True, cwd=REPO, timeout=120)
    assert done.returncode == 2 and "exists" in done.stderr and "commission 1/6" not in done.stderr
    assert (tmp_path / "tuned.yaml").read_text() == "mine\n" and len(done.stderr.strip().splitlines()) == 1


# The two real-time tests below are about the signal, not the link: the emulator answers from a
# thread of the (loaded) test process, so give each reply two periods and let ten missed ones in a
# row pass before the link faults (the shipped 3 stopped identify before its pulse on a loaded CI).
_LOADED_HOST_LINK = {"read_budget": 2.0, "write_budget": 2.0, "max_failed_ticks": 10}


def _signal_while_identify_drives(tmp_path: Path, command: list[str], signum: int):
    """Run `rip-daemon COMMAND --config rig.yaml` against the emulated RoboClaw on a pty, send
    `signum` as soon as identify's arm pulse drives the motor (early: on a loaded machine a long
    wait only adds chances of a missed reply); returns the ended process, its stderr up to the
    signal and after it, and the stopped emulator, for the caller's assertions."""
    import time

    from rip_daemon.config_yaml import parse_yaml
    from tests.roboclaw_emulator import RoboclawEmulator

    emulator = RoboclawEmulator(time.monotonic, sim=SimConfig(initial_state=HANGING)).start()
    try:
        data = parse_yaml((REPO / "config" / "roboclaw.yaml").read_text())
        data["driver"]["roboclaw"].update(port=emulator.path, **_LOADED_HOST_LINK)
        data["telemetry"] = {"path": None}
        config = tmp_path / "rig.yaml"
        config.write_text(yaml.safe_dump(data))
        proc = subprocess.Popen([sys.executable, "-m", "rip_daemon", command[0], "--config", str(config), *command[1:]],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO)
        seen = []
        for line in proc.stderr:     # type: ignore[union-attr]
            seen.append(line)
            if "identify: pulse" in line:
                break
        assert emulator.wait_for(lambda: emulator.duty != 0, timeout=5.0), "".join(seen)   # it is driving
        proc.send_signal(signum)
        rest = proc.communicate(timeout=30)[1]
    finally:
        emulator.stop()
    return proc, "".join(seen), rest, emulator


def test_sigterm_while_identify_drives_the_roboclaw_ends_at_duty_0_and_writes_nothing(tmp_path: Path,
                                                                                   signum=signal.SIGTERM) -> None:
    """Real time is the point: the command in its own process drives the emulated RoboClaw on a
    pty; SIGTERM as soon as identify's arm pulse drives the motor. The host's last command on the
    wire is duty 0 (not the device's serial timeout), and no config (nor a temporary) is left."""
    proc, seen, rest, emulator = _signal_while_identify_drives(
        tmp_path, ["commission", "-o", str(tmp_path / "t.yaml")], signum)
    assert proc.returncode == 130, seen + rest
    assert emulator.duty == 0 and emulator.last_duty_command == 0
    assert "no config was written" in rest and sorted(os.listdir(tmp_path)) == ["rig.yaml"]


def test_too_few_samples_and_a_linear_plant_are_refused(tmp_path: Path) -> None:
    config = tmp_path / "rig.yaml"
    config.write_text(RIG_CONFIG)
    base = [sys.executable, "-m", "rip_daemon", "commission", "--config", str(config), "-o", str(tmp_path / "t.yaml")]
    few = subprocess.run(base + ["--samples", "9"], capture_output=True, text=True, cwd=REPO, timeout=60)
    assert few.returncode == 2 and "--samples" in few.stderr
    config.write_text(RIG_CONFIG.replace("kind: sim\n  sim:\n", "kind: sim\n  sim:\n    dynamics: linear\n"))
    linear = subprocess.run(base, capture_output=True, text=True, cwd=REPO, timeout=60)
    assert linear.returncode == 2 and "linear" in linear.stderr and not (tmp_path / "t.yaml").exists()


def test_identify_ended_by_a_signal_leaves_duty_0_on_the_wire(tmp_path: Path, signum=signal.SIGHUP) -> None:
    """`identify` alone, in real time on the emulated RoboClaw: SIGHUP (a closed SSH session) while
    it drives ends it at duty 0 on the wire, exit 130, not a process killed with the motor at its
    last voltage (SIGTERM takes the same handler: the commission test above sends that one)."""
    proc, seen, rest, emulator = _signal_while_identify_drives(tmp_path, ["identify"], signum)
    assert proc.returncode == 130, seen + rest
    assert emulator.duty == 0 and emulator.last_duty_command == 0
    assert "interrupted" in rest and "closed at 0 V" in rest


def test_the_check_draws_the_delay_inside_identify_s_interval_not_the_input_s_sim() -> None:
    """A sampled rig has the delay drawn inside the identified interval (whole periods on the
    readings, the rest on the write), whatever the input config's own sim says (a RoboClaw or
    QNET config has none; a sim's is the rig's truth, which the check may not know)."""
    import dataclasses

    from rip_daemon.commission.check import CheckSpec, _on_rig, draw

    config = parse_config(RIG_CONFIG)
    spec = CheckSpec(config=config, intervals={}, coulomb=(0.002, 0.004), deadband=(0.5, 0.7), seed=1,
                     swing_up=False, delay_ticks=(1.2, 1.6))
    for index in range(5):
        drawn = draw(spec, index)
        assert 1.2 <= drawn["delay_ticks"] <= 1.6
        sim = _on_rig(dataclasses.replace(config), drawn, HANGING).driver.settings
        assert sim.delay_ticks == 1 and sim.io_delay_s == pytest.approx((drawn["delay_ticks"] - 1) * PERIOD)
    none = CheckSpec(config=config, intervals={}, coulomb=(0.002, 0.004), deadband=(0.5, 0.7), seed=1, swing_up=False)
    sim = _on_rig(config, draw(none, 0), HANGING).driver.settings
    assert sim.delay_ticks == 0 and sim.io_delay_s == 0.0   # RIG_CONFIG's sim reads one tick late: not used


def test_the_check_draws_together_what_identify_ties_together() -> None:
    """With identify's covariance the check draws the fitted parameters jointly: two the data tie
    together (here the arm's mass and the torque constant, correlation 0.98) stay tied, each
    still spreading over its own interval, and nothing leaves the bounds the fit searched in;
    drawn inside each interval alone, the same two are unrelated (the rigs the recordings rule out)."""
    from rip_daemon.commission.check import CheckSpec, draw
    from rip_daemon.identify.fit import JointUncertainty
    from rip_daemon.identify.model import FITTED, NAMES, theta_from, Effects

    config = parse_config(RIG_CONFIG)
    plant = config.plant
    mean = np.array(theta_from(plant, Effects(arm_coulomb=0.003, arm_stiction=0.004, deadband=0.6,
                                              deadband_negative=0.6, delay_ticks=1.0)))
    n = len(NAMES)
    sd = np.full(n, 1e-6)
    m, k = NAMES.index("arm_mass"), NAMES.index("torque_constant")
    sd[m] = sd[k] = 0.3
    corr = np.eye(n)
    corr[m, k] = corr[k, m] = 0.98
    lower, upper = mean - 10.0, mean + 10.0
    upper[m] = mean[m] + 0.3     # one sd above: a bound the draws must respect
    covariance = JointUncertainty(mean=mean, covariance=corr * np.outer(sd, sd), lower=lower, upper=upper).as_dict()
    intervals = {name: (math.exp(mean[i] - 1.96 * sd[i]), math.exp(mean[i] + 1.96 * sd[i]))
                 for i, name in enumerate(NAMES) if name in FITTED}
    joint = CheckSpec(config=config, intervals=intervals, coulomb=(0.002, 0.004), deadband=(0.5, 0.7), seed=3,
                      swing_up=False, delay_ticks=(0.5, 1.5), covariance=covariance)
    alone = dataclasses.replace(joint, covariance=None)
    together = [draw(joint, i) for i in range(400)]
    apart = [draw(alone, i) for i in range(400)]

    def log_corr(rows):
        return np.corrcoef([math.log(r["plant"]["arm_mass"]) for r in rows],
                           [math.log(r["plant"]["torque_constant"]) for r in rows])[0, 1]

    assert log_corr(together) > 0.9 and abs(log_corr(apart)) < 0.2
    masses = np.log([r["plant"]["arm_mass"] for r in together])
    assert masses.max() <= upper[m] and masses.min() < mean[m] - 1.5 * sd[m]
    assert np.mean(masses >= upper[m] - 0.03) < 0.05   # drawn again, not piled on the bound: a truncated normal
    torques = np.log([r["plant"]["torque_constant"] for r in together])
    assert 0.15 < torques.std() < 0.3   # its own spread, narrowed by the tied mass's truncation above
    assert all(r["arm_coulomb"] == pytest.approx(0.003, abs=0.0001) and r["delay_ticks"] == pytest.approx(1.0, abs=0.01)
               for r in together)
    for name in ("pendulum_mass", "armature_resistance"):   # given, not fitted: as given when drawn jointly
        assert all(r["plant"][name] == getattr(plant, name) for r in together)
        assert all(abs(r["plant"][name] / getattr(plant, name) - 1) <= 0.05 + 1e-12 for r in apart)
        assert len({r["plant"][name] for r in apart}) == len(apart)


def test_a_covariance_of_another_model_is_refused() -> None:
    from rip_daemon.identify.joint import draw_fit_vector

    with pytest.raises(ValueError, match="coordinates"):
        draw_fit_vector({"coordinates": ["arm_mass"], "mean": [0.0], "matrix": [[1.0]], "lower": [-1.0],
                         "upper": [1.0]}, np.random.default_rng(0))


def test_a_rig_no_swing_up_can_reach_is_said_before_the_check(tmp_path: Path) -> None:
    """Table 1's pendulum damping (5e-4): bang-bang pumping at 10 V gets short of the top, so
    every swing-up sample would fail; the design step says so and names --no-swing-up."""
    from rip_daemon.commission.command import NotTuned, _design

    config_path = tmp_path / "rig.yaml"
    config_path.write_text(RIG_CONFIG)
    config = load_config(str(config_path))
    plant = {**yaml.safe_load(RIG_CONFIG)["plant"], "pendulum_damping": 5e-4}
    identified = {"plant": plant, "compensation": {"deadband": 0.6, "coulomb": 0.7}, "delay_ticks": 0.0}
    with pytest.raises(NotTuned, match="no swing-up can reach the upright.*--no-swing-up"):
        _design(config, identified, swing_up=True)
    tuned, data, _ = _design(config, identified, swing_up=False)   # without it the design goes on
    assert "swing_up" not in data["controller"]


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGHUP, signal.SIGINT])
def test_both_signals_raise_keyboard_interrupt_inside_and_only_inside(signum) -> None:
    """rip_daemon/interrupts.py: the handler both real-time tests above rely on, for each signal:
    the first raises, a second while the way out runs (the driver's 0 V) is ignored; outside the
    block the previous handler is back."""
    import os
    import time

    from rip_daemon.interrupts import interrupts_as_ctrl_c

    before = signal.getsignal(signum)
    second_ignored = False
    with pytest.raises(KeyboardInterrupt):
        with interrupts_as_ctrl_c():
            try:
                os.kill(os.getpid(), signum)
                time.sleep(5.0)   # the handler raises at once, out of the sleep
            finally:              # the way out: a second signal now must not raise again
                os.kill(os.getpid(), signal.SIGTERM)
                time.sleep(0.05)
                second_ignored = True
    assert second_ignored
    assert signal.getsignal(signum) is before


@pytest.mark.parametrize("close_error", [False, True], ids=["closed", "close-failed"])
def test_an_interrupt_mid_pulse_says_how_the_sign_check_s_driver_closed(close_error: bool) -> None:
    """commission step 1 wraps the sign check in interrupts.closing_said: a Ctrl-C (or SIGTERM)
    while the pulse drives the motor ends at 0 V on the device, and the message is read from the
    driver's close_error after its close ran (not assumed)."""
    import re

    from hal.sim.config import FaultConfig
    from rip_daemon.interrupts import Interrupted, closing_said

    faults = (FaultConfig(at=0.0, kind="close_error"),) if close_error else ()
    driver, clock = sim_driver(faults=faults)
    driven: list[float] = []

    def sleep_until(t: float) -> None:
        if driver.is_open and driver.applied_voltage != 0.0:
            driven.append(driver.applied_voltage)
            raise KeyboardInterrupt
        clock.sleep_until(t)

    said = ("closing the driver failed (sim driver: closing" if close_error else "the driver closed at 0 V")
    with pytest.raises(Interrupted, match=re.escape(said)):
        with closing_said(driver):
            check_signs(driver, sleep_until, clock.now, PERIOD, 3.0, nominal_response(table1(), PERIOD),
                        sign_keys("sim"))
    assert driven and driven[0] != 0.0                         # it was interrupted while driving
    assert driver.applied_voltage == 0.0 and not driver.is_open  # the device side: 0 V, closed


def _steps_so_far(check: bool) -> dict:
    """What commission's steps found before refusing: signs, identify's result, perhaps a check."""
    plant = dict(yaml.safe_load(RIG_CONFIG)["plant"])
    identified = {"plant": plant, "friction": {"arm_coulomb": 0.003}, "amplifier": {"deadband": 0.6},
                  "confidence": {"arm_coulomb": [0.002, 0.004], "deadband": [0.5, 0.7], "arm_mass": [0.09, 0.11]},
                  "residual_rms": {"fit": 0.004, "held_out": 0.02},
                  "model_fits": {"value": check, "reason": "the held-out residual is 5x the fitted one"}}
    result = {"config": "rig.yaml", "output": "tuned.yaml", "identified": identified,
              "signs": {"hanging_rad": 0.001, "arm_move_rad": 0.2, "arm_correlation": 0.98, "pendulum_correlation": 0.95}}
    if check:
        result["check"] = {"samples": 200, "passed": 150, "fraction": 0.75, "swing_up": True, "seed": 0,
                           "margins": {"phase_margin_deg": 40.0, "delay_margin_s": 0.01, "gain_margin_lower": 0.5,
                                       "gain_margin_upper": 2.0},
                           "attempts": [{"design": "as designed", "fraction": 0.75}], "retuned": []}
    return result


@pytest.mark.parametrize("check", [False, True], ids=["model-does-not-fit", "check-failed"])
def test_a_refusal_still_prints_its_json_and_its_report_says_why(check: bool, capsys) -> None:
    """Exit 5 (no config it can trust) still answers --json: the steps that ran, `refused` with the
    reason, `output` null (nothing was written); the report names the refusal and stops there."""
    import argparse

    from rip_daemon.commission.command import _refused, _SoFar
    from rip_daemon.commission.report import markdown

    so_far = _SoFar(result=_steps_so_far(check), period_s=PERIOD)
    _refused(argparse.Namespace(json=True, report=None), so_far, "no design passed the check")
    printed = json.loads(capsys.readouterr().out)
    assert printed["refused"] == "no design passed the check" and printed["output"] is None
    assert printed["signs"]["arm_correlation"] == 0.98 and printed["identified"]["model_fits"]["value"] is check
    assert ("check" in printed) is check
    text = markdown({**so_far.result, "output": None, "refused": "no design passed the check"}, [])
    assert text.rstrip().endswith("**Refused** (exit 5): no design passed the check; no config was written.")
    assert ("## 3-4. Design and check" in text) is check and "## 6. Verification" not in text
    _refused(argparse.Namespace(json=False, report=None), so_far, "x")
    assert capsys.readouterr().out == ""                   # without --json, stdout stays empty


def _sigterm_after(seconds: float):
    """A real SIGTERM to this process after `seconds` (a thread's timer: the handler runs in the main thread)."""
    import threading

    timer = threading.Timer(seconds, os.kill, (os.getpid(), signal.SIGTERM))
    timer.start()
    return timer


def _realtime_rig(tmp_path: Path):
    data = yaml.safe_load(RIG_CONFIG)
    data["driver"]["sim"]["realtime"] = True
    path = tmp_path / "rig.yaml"
    path.write_text(yaml.safe_dump(data))
    return load_config(str(path))


@pytest.mark.parametrize("step", ["signs", "verify"])
def test_a_sigterm_in_a_step_that_drives_says_how_its_driver_closed(tmp_path: Path, step: str) -> None:
    """Real time and a real signal, in process: commission's sign check and its verification, each
    on the real-time sim inside interrupts_as_ctrl_c, turn SIGTERM into Interrupted saying the
    driver closed at 0 V (what the command prints), not a bare KeyboardInterrupt."""
    from rip_daemon.commission import command
    from rip_daemon.interrupts import Interrupted, interrupts_as_ctrl_c

    config = _realtime_rig(tmp_path)
    run = {"signs": lambda: command._check_signs(config, 3.0),
           "verify": lambda: command._verify(config, swing_up=False)}[step]
    before = signal.signal(signal.SIGTERM, lambda *_: None)   # a signal landing outside the block is harmless
    timer = _sigterm_after(0.4)
    said = "no interrupt: the step ended before the signal"
    try:
        with interrupts_as_ctrl_c():
            run()
    except Interrupted as exc:
        said = str(exc)
    except KeyboardInterrupt:
        said = "a bare KeyboardInterrupt: nothing said how the driver closed"
    finally:
        timer.cancel()
        timer.join()   # a timer already past its wait still sends: let it, while the no-op handler stands
        signal.signal(signal.SIGTERM, before)
    assert said == "the driver closed at 0 V"


def test_a_refusal_through_the_command_prints_json_and_says_why_there_is_no_report(tmp_path: Path, monkeypatch,
                                                                                  capsys) -> None:
    """The command's own wiring of exit 5: the sign check and identify's experiments run on the
    lockstep sim; the fit (seconds of CPU, tested in test_identify*.py) is replaced by one that
    refuses the recording, which commission turns into exit 5, --json still printed (the signs,
    `refused`, output null), no config and no report (stderr says why)."""
    import argparse

    import rip_daemon.identify.fit as fit_module
    from rip_daemon.commission import command
    from rip_daemon.config import load_config as load

    def no_fit(*args, **kwargs):
        raise ValueError("the recordings are too short to fit (need at least 3 s of experiment)")

    monkeypatch.setattr(fit_module, "fit", no_fit)
    (tmp_path / "rig.yaml").write_text(RIG_CONFIG)
    args = argparse.Namespace(config=str(tmp_path / "rig.yaml"), output=str(tmp_path / "tuned.yaml"), json=True,
                              report=str(tmp_path / "report"), no_verify=True, no_swing_up=False, samples=200, seed=0,
                              workers=1, dask=None, voltage=3.0, arm_limit=1.0)
    assert command.run(args, load) == 5
    out = capsys.readouterr()
    printed = json.loads(out.out)
    assert printed["refused"].startswith("identify: the recordings are too short") and printed["output"] is None
    assert printed["signs"]["arm_correlation"] > 0.5 and "identified" not in printed
    assert "no config was written" in out.err and "no report in" in out.err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rig.yaml"]


def test_an_interrupt_before_the_driver_opened_says_nothing_was_driven() -> None:
    from rip_daemon.interrupts import Interrupted, closing_said

    driver, _ = sim_driver()
    with pytest.raises(Interrupted, match="^the driver had not opened: nothing was driven$"):
        with closing_said(driver):
            raise KeyboardInterrupt   # e.g. Ctrl-C while the port was still being opened


def test_an_interrupt_during_the_open_s_0_v_write_is_not_called_0_v() -> None:
    """Ctrl-C while open() writes its first 0 V: the device is released, and what the caller says
    afterwards is that 0 V was not confirmed, not that the driver closed at 0 V."""
    from hal.sim.driver import SimDriver
    from rip_daemon.interrupts import Interrupted, closing_said

    class InterruptedAtOpen(SimDriver):
        def _write(self, volts: float) -> float:
            raise KeyboardInterrupt

    driver = InterruptedAtOpen(SimConfig(initial_state=HANGING), DriverContext(clock=VirtualClock().now,
                                                                                 voltage_limit=3.0, period_s=PERIOD))
    with pytest.raises(Interrupted, match="closing the driver failed .*0 V at open not confirmed.*may still be energised"):
        with closing_said(driver):
            with driver:
                pass
    assert not driver.is_open
