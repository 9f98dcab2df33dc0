"""`identify`: the experiments' safety at the device side, the fit on a rig whose truth it never
sees, and the command line."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
import yaml

from furuta import FurutaParameters
from furuta.linear import linearise
from hal import DriverContext, create_driver
from hal.sim.config import AmplifierConfig, FrictionConfig
from rip_daemon.identify.experiment import ExperimentStopped, Plan, run_experiments
from rip_daemon.identify.model import FITTED
from rip_daemon.run.clock import VirtualClock
from rip_daemon.run.session import with_sim_driver
from tests.conftest import PAPER_SIM

# one worker runs this file under `pytest -n 2 --dist loadgroup`, so its module fixture runs once
pytestmark = pytest.mark.xdist_group("identify-fit")

HANGING = (0.0, math.pi, 0.0, 0.0)


def sim_driver(config, clock, *, initial_state=HANGING, **sim):
    settings = dataclasses.replace(with_sim_driver(config, initial_state=initial_state).driver.settings, **sim)
    return create_driver("sim", settings, DriverContext(clock=clock.now, voltage_limit=3.0, period_s=config.period_s))


def hidden_rig(plant):
    """A rig 15-26 % off Table 1 in four parameters (a heavy, long arm: the hardest kind for the
    fit, where the arm's inertia and the motor's gain scale together) with the issue's goal
    effects: Coulomb friction 3 mN m with stiction 1.4x it, a 0.5 V deadband, an amplifier of
    gain 0.9 and offset +0.05 V, and readings one tick late. The motor's torque constant is the
    config's: the gain is measured against it."""
    truth = dataclasses.replace(plant, arm_mass=plant.arm_mass * 1.15, arm_length=plant.arm_length * 1.26,
                                pendulum_damping=plant.pendulum_damping * 1.21, arm_friction=plant.arm_friction * 0.78)
    return truth, {"plant": truth, "friction": FrictionConfig(arm_coulomb=0.003, arm_stiction=0.0042),
                   "amplifier": AmplifierConfig(deadband=0.5, gain=0.9, offset=0.05), "delay_ticks": 1}


def commanded(truth, gain=0.9):
    """The rig seen from the commanded voltage (what identify's plant: is): torque per commanded
    volt g Kt, and Br taking up what g changes in the back-EMF term Kt Km / Rm."""
    return dataclasses.replace(truth, torque_constant=gain * truth.torque_constant,
                               arm_friction=truth.arm_friction + (1 - gain) * truth.torque_constant
                               * truth.back_emf_constant / truth.armature_resistance)


@pytest.fixture(scope="module")
def identified(tmp_path_factory):
    """The experiments on the hidden rig, shortened (3 s of free swing, the coasting pulses, 8 s
    of excitation), and the fit as a user runs it: `identify --from` the recording, from Table 1,
    writing the plant block and the plot."""
    from rip_daemon.config import load_config
    from rip_daemon.identify.command import write_recording
    from tests.test_cli_bad_input import run_cli

    config = load_config(PAPER_SIM)
    truth, rig = hidden_rig(config.plant)
    clock = VirtualClock()
    plan = Plan(swing_s=3.0, excite_s=8.0, resonance_rad_s=math.sqrt(1.5 * config.plant.gravity / config.plant.pendulum_length))
    rows = run_experiments(sim_driver(config, clock, **rig), clock.sleep_until, clock.now, config.period_s, plan)
    folder = tmp_path_factory.mktemp("identify")
    write_recording(str(folder / "rec.csv"), rows)
    proc = run_cli("identify", "--config", str(PAPER_SIM), "--from", str(folder / "rec.csv"), "--json",  # the guess is Table 1
                   "-o", str(folder / "plant.yaml"), "--png", str(folder / "fit.png"), cwd=folder)
    assert proc.returncode == 0, proc.stderr
    return config, truth, rows, json.loads(proc.stdout), folder


def estimates(summary) -> dict:
    f, a = summary["friction"], summary["amplifier"]
    return {**{n: summary["plant"][n] for n in FITTED}, **f,
            **{k: a[k] for k in ("deadband", "deadband_negative", "gain", "offset")}, "delay_ticks": summary["delay_ticks"]}


def test_the_fit_recovers_what_the_design_needs(identified):
    """The issue's goals on its rig: [A B] (from the commanded voltage) within 3 %, Coulomb within
    15 %, the deadband within 0.1 V, the gain within 5 %."""
    config, truth, rows, summary, _ = identified
    a, b = linearise(commanded(truth))
    a2, b2 = linearise(FurutaParameters(**summary["plant"]))
    assert np.linalg.norm(np.hstack([a2 - a, b2 - b])) / np.linalg.norm(np.hstack([a, b])) < 0.03
    assert summary["friction"]["arm_coulomb"] == pytest.approx(0.003, rel=0.15)
    assert abs(summary["amplifier"]["deadband"] - 0.5) < 0.1 and abs(summary["amplifier"]["deadband_negative"] - 0.5) < 0.1
    assert summary["amplifier"]["gain"] == pytest.approx(0.9, rel=0.05)
    assert summary["plant"]["pendulum_mass"] == config.plant.pendulum_mass  # given, not fitted
    assert summary["residual_rms"]["held_out"] < 0.005 and summary["segments"]["held_out"] >= 1


def test_the_rig_effects_the_simple_model_lacked_are_found(identified):
    """Stiction apart from Coulomb, the offset and the delay between a write and the readings."""
    _, _, _, summary, _ = identified
    assert summary["friction"]["arm_stiction"] == pytest.approx(0.0042, rel=0.2)
    assert summary["friction"]["arm_stiction"] > summary["friction"]["arm_coulomb"]
    assert abs(summary["amplifier"]["offset"] - 0.05) < 0.04
    assert abs(summary["delay_ticks"] - 1.0) < 0.3
    assert summary["model_fits"]["value"] is True and "within" in summary["model_fits"]["reason"]
    assert summary["residual_rms"]["floor"] == pytest.approx(2 * math.pi / 2048 / math.sqrt(12), rel=1e-6)


def test_the_intervals_hold_the_estimate_and_mostly_the_truth(identified):
    """Jackknife intervals over segments; on this one rig most hold the truth (the benchmark
    counts it over many)."""
    _, truth, _, summary, _ = identified
    estimate = estimates(summary)
    eff = commanded(truth)
    true_values = {**{n: getattr(eff, n) for n in FITTED}, "arm_coulomb": 0.003, "arm_stiction": 0.0042,
                   "deadband": 0.5, "deadband_negative": 0.5, "gain": 0.9, "offset": 0.05, "delay_ticks": 1.0}
    for name, (low, high) in summary["confidence"].items():
        assert low <= estimate[name] <= high, name
    held = sum(summary["confidence"][n][0] <= v <= summary["confidence"][n][1] for n, v in true_values.items())
    assert held >= len(true_values) - 3


def test_the_covariance_is_the_joint_of_the_intervals(identified):
    """--json's `covariance`: the fit vector's (log for the plant's fitted parameters), symmetric
    and of full rank (the jackknife's own is not: fewer segments than parameters), each plant
    parameter's mean +/- 1.96 sd its 95 % interval (and the upper end of Coulomb, deadband and
    delay), the mean inside the fit's bounds, and the parameters it ties together correlated."""
    from rip_daemon.identify.model import NAMES

    _, _, _, summary, _ = identified
    cov = summary["covariance"]
    assert cov["coordinates"] == list(NAMES) and cov["log"] == list(FITTED)
    mean, matrix = np.array(cov["mean"]), np.array(cov["matrix"])
    assert matrix.shape == (len(NAMES), len(NAMES)) and np.allclose(matrix, matrix.T)
    sd = np.sqrt(np.diag(matrix))
    assert np.linalg.eigvalsh(matrix / np.outer(sd, sd)).min() > 0.04   # JOINT_RIDGE 0.05, less rounding
    assert summary["segments"]["fitted"] - 1 < len(NAMES)   # so the jackknife alone would be singular
    assert np.all(np.array(cov["lower"]) <= mean) and np.all(mean <= np.array(cov["upper"]))
    for i, name in enumerate(NAMES):
        if name in FITTED:
            assert summary["plant"][name] == pytest.approx(math.exp(mean[i]), rel=1e-9), name
            low, high = math.exp(mean[i] - 1.959964 * sd[i]), math.exp(mean[i] + 1.959964 * sd[i])
            assert summary["confidence"][name] == pytest.approx([low, high], rel=1e-6), name
        elif name in ("arm_coulomb", "deadband", "delay_ticks"):
            assert summary["confidence"][name][1] == pytest.approx(mean[i] + 1.959964 * sd[i], rel=1e-6), name
    corr = matrix / np.outer(sd, sd)
    assert np.abs(corr - np.eye(len(NAMES))).max() > 0.5


def test_the_experiments_stay_within_their_bounds(identified):
    config, _, rows, _, _ = identified
    assert max(abs(r[3]) for r in rows) <= 3.0 + 1e-12
    assert max(abs(r[1] - rows[0][1]) for r in rows) <= 1.0
    assert rows[-1][3] == 0.0


def test_the_arm_limit_stops_at_once_at_0_v(paper_config):
    clock = VirtualClock()
    driver = sim_driver(paper_config, clock)
    with pytest.raises(ExperimentStopped, match="arm passed") as info:
        run_experiments(driver, clock.sleep_until, clock.now, paper_config.period_s, Plan(arm_limit=0.02))
    assert driver.applied_voltage == 0.0                  # the simulated motor, after the stop
    assert max(abs(r[1] - info.value.rows[0][1]) for r in info.value.rows) <= 0.02


def test_nothing_is_driven_unless_the_pendulum_hangs_still(paper_config):
    clock = VirtualClock()
    driver = sim_driver(paper_config, clock, initial_state=(0.0, 0.05, 0.0, 0.0), held_until=10.0)
    with pytest.raises(ExperimentStopped, match="must hang") as info:
        run_experiments(driver, clock.sleep_until, clock.now, paper_config.period_s, Plan())
    assert all(r[3] == 0.0 for r in info.value.rows) and driver.applied_voltage == 0.0


def test_the_cli_refits_a_recording_and_writes_a_plant_block(identified):
    from rip_daemon.config import config_from_data
    from rip_daemon.run.session import design_from_config

    _, truth, _, summary, folder = identified
    for key in ("plant", "friction", "amplifier", "confidence", "residual_rms", "delay_ticks", "model_fits"):
        assert key in summary
    for key in ("gain", "offset", "deadband", "deadband_negative"):
        assert key in summary["amplifier"]
    assert "arm_stiction" in summary["friction"] and isinstance(summary["model_fits"]["value"], bool)
    block = yaml.safe_load((folder / "plant.yaml").read_text())
    doc = yaml.safe_load(PAPER_SIM.read_text())
    doc["plant"] = block["plant"]
    doc["controller"]["compensation"] = block["controller"]["compensation"]
    cfg = config_from_data(doc)  # ready to paste: the loader takes it as it is
    assert cfg.plant.arm_length == pytest.approx(truth.arm_length, rel=0.05)  # Table 1 is 26 % short
    assert cfg.plant == FurutaParameters(**summary["plant"])
    assert design_from_config(cfg).disturbance is not None  # the suggested observer designs
    assert (folder / "fit.png").read_bytes()[:4] == b"\x89PNG"


def test_o_writes_the_rig_effects_where_the_sim_takes_them(identified):
    """The twin's driver.sim block loads as a config and carries the gain, offset, stiction and
    delay; its plant has the config's torque constant, so gain x Kt is the fitted plant's."""
    from rip_daemon.config import config_from_data

    _, _, _, summary, folder = identified
    twin = yaml.safe_load((folder / "plant.yaml").read_text())["driver"]["sim"]
    doc = yaml.safe_load(PAPER_SIM.read_text())
    doc["driver"]["sim"].update(twin)
    sim = config_from_data(doc).driver.settings
    assert sim.amplifier.gain == summary["amplifier"]["gain"] and sim.amplifier.offset == summary["amplifier"]["offset"]
    assert sim.friction.arm_stiction == summary["friction"]["arm_stiction"] and sim.delay_ticks == 1
    assert sim.plant.torque_constant == FurutaParameters().torque_constant
    assert sim.amplifier.gain * sim.plant.torque_constant == pytest.approx(summary["plant"]["torque_constant"])


@pytest.mark.parametrize("content, fragment", [(None, "cannot read"), ("t,alpha\n0,0\n", "missing columns"),
                                               ("t,alpha,beta,u\n0,0,x,0\n", "not a number")])
def test_bad_recordings_are_refused_in_one_line(tmp_path, content, fragment):
    from tests.test_cli_bad_input import run_cli

    path = tmp_path / "rec.csv"
    if content is not None:
        path.write_text(content)
    proc = run_cli("identify", "--config", str(PAPER_SIM), "--from", str(path), cwd=tmp_path)
    assert proc.returncode == 2 and proc.stdout == "" and fragment in proc.stderr
    assert len(proc.stderr.splitlines()) == 1 and "Traceback" not in proc.stderr


def test_the_experiments_complete_on_the_ideal_rig_within_the_arm_limit(paper_config):
    """No friction to stop the arm: the pulse pair and the pull must keep it within 1 rad."""
    clock = VirtualClock()
    driver = sim_driver(paper_config, clock)
    arm = []

    rows = run_experiments(driver, lambda t: (clock.sleep_until(t), arm.append(driver.ground_truth()[0])),
                           clock.now, paper_config.period_s, Plan())
    assert len(rows) > 3000 and max(abs(a) for a in arm) < 1.0  # the true arm, not the recorded one
    assert driver.applied_voltage == 0.0


@pytest.mark.parametrize("kind, words, driver_failed", [
    ("nan", "not a number", False), ("frozen_encoder", "arm count has not changed", False),
    ("read_error", "driver error", True), ("encoder_jump", "jumped", False)])
def test_a_bad_reading_or_a_driver_error_stops_at_0_v(paper_config, kind, words, driver_failed):
    from hal.sim.config import FaultConfig

    clock = VirtualClock()
    driver = sim_driver(paper_config, clock, faults=(FaultConfig(at=10.0, kind=kind),))  # in the excitation:
    # the arm is driven most of the time there, which the frozen-encoder rule needs to see anything
    volts_after = []

    def sleep(t):
        clock.sleep_until(t)
        if t > 10.0:
            volts_after.append(driver.applied_voltage)

    with pytest.raises(ExperimentStopped, match=words) as info:
        run_experiments(driver, sleep, clock.now, paper_config.period_s, Plan(frozen_voltage=0.3))
    assert info.value.driver_failed is driver_failed and info.value.confirmed_off
    assert driver.applied_voltage == 0.0          # the simulated motor, after the stop
    assert len(volts_after) < 0.6 / paper_config.period_s  # stopped within 0.6 s of the fault


def test_no_segment_crosses_a_late_sample(identified):
    from rip_daemon.identify.fit import segments_of

    config, _, rows, _, _ = identified
    regular = segments_of(rows, config.period_s)
    late = [list(r) for r in rows]
    for r in late[1000:]:
        r[0] += 0.5 * config.period_s  # one tick half a period late: every later time moves on
    broken = segments_of(late, config.period_s)
    n = len(regular[0].volts)
    def crosses(seg) -> bool:  # the late step lies between rows 999 and 1000; the rates reach 5 rows out
        return seg.start - 5 <= 999 and seg.start + n + 1 + 5 >= 1000

    assert any(crosses(s) for s in regular) and not any(crosses(s) for s in broken)
    assert [s.start for s in broken if s.start + n < 994] == [s.start for s in regular if s.start + n < 994]


def test_a_balancing_recording_or_a_missing_folder_is_refused_before_any_work(tmp_path):
    from tests.test_cli_bad_input import run_cli

    upright = tmp_path / "balancing.csv"
    upright.write_text("t,alpha,beta,u\n" + "".join(f"{0.005 * k},0,0.01,0.1\n" for k in range(400)))
    proc = run_cli("identify", "--config", str(PAPER_SIM), "--from", str(upright), cwd=tmp_path)
    assert proc.returncode == 2 and "not hanging" in proc.stderr and len(proc.stderr.splitlines()) == 1
    proc = run_cli("identify", "--config", str(PAPER_SIM), "-o", str(tmp_path / "no" / "p.yaml"), cwd=tmp_path)
    assert proc.returncode == 2 and "folder does not exist" in proc.stderr and "identify:" not in proc.stderr
