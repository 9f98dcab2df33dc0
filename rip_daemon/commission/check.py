"""Commissioning step 4: the tuned config checked before the motor sees it.

Each sample draws a true rig from identify's joint uncertainty (its `covariance`: the fitted
parameters, the Coulomb friction, the deadband and the delay together, rip_daemon/identify/joint.py),
with the parameters identify takes as given at their values: the fitted ones absorb an error in
them (a wrong Rm moves the fitted Kt), and drawing them apart would undo the ties the joint keeps.
Without a covariance (CheckSpec.covariance None) every parameter is drawn inside its own interval
instead, the given ones within +/- GIVEN_SPREAD. Each sample runs the daemon's own loop on the
lockstep sim: a balance from near upright with
a 0.5 rad move and back, and (with the swing-up) a swing-up from hanging that must be caught
within SWING_GOAL_S and still be balancing at the end. A sample passes when both do. Samples are
seeded by (seed, index), so the verdict does not depend on which worker ran them.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Optional

import numpy as np

from hal import driver_config_class
from rip_daemon.config import Config
from rip_daemon.control.reference import Step
from rip_daemon.robustness.sampling import VARIED
from rip_daemon.run.session import with_sim_driver
from rip_daemon.run.simulate import run_simulation
from rip_daemon.identify.joint import draw_rig
from rip_daemon.identify.model import MAX_DELAY_TICKS
from rip_daemon.schema import validate

GIVEN_SPREAD = 0.05     # +/- share of a parameter identify takes as given (pendulum mass, Km, Rm)
BALANCE_S, SWING_S, SWING_GOAL_S = 8.0, 8.0, 5.0
MOVE_RAD = 0.5
PASS_FRACTION = 0.98


@dataclass(frozen=True)
class CheckSpec:
    """What every sample shares: the tuned config, the identified uncertainty, the seed."""

    config: Config
    intervals: dict[str, tuple[float, float]]   # plant parameter -> 95 % interval
    coulomb: tuple[float, float]                 # N m
    deadband: tuple[float, float]                # V
    seed: int
    swing_up: bool
    delay_ticks: tuple[float, float] = (0.0, 0.0)   # periods from a write to its effect on the readings
    covariance: Optional[dict[str, Any]] = None     # identify --json's `covariance`: drawn jointly when given


def draw(spec: CheckSpec, index: int) -> dict[str, Any]:
    """Sample `index`'s true rig: the fitted parameters, friction, deadband and delay drawn together
    from the fit's covariance (the given ones as given), or each inside its interval (the given
    ones within GIVEN_SPREAD)."""
    rng = np.random.default_rng([spec.seed, index, 7])
    nominal = spec.config.plant
    if spec.covariance is not None:
        plant, effects = draw_rig(spec.covariance, nominal, rng)
        truth = {name: float(getattr(plant, name)) for name in VARIED}
        coulomb, deadband, delay = effects.arm_coulomb, effects.deadband, effects.delay_ticks
    else:
        truth = {}
        for name in VARIED:
            value = getattr(nominal, name)
            lo, hi = spec.intervals.get(name, (value * (1 - GIVEN_SPREAD), value * (1 + GIVEN_SPREAD)))
            truth[name] = float(rng.uniform(min(lo, hi), max(lo, hi)))
        coulomb = float(rng.uniform(*sorted(spec.coulomb)))
        deadband = float(rng.uniform(*sorted(spec.deadband)))
        low, high = sorted(spec.delay_ticks)   # within what the fit can tell (its bound: identify.model)
        delay = float(rng.uniform(max(0.0, low), min(high, MAX_DELAY_TICKS)))
    return {"plant": truth, "arm_coulomb": max(0.0, coulomb), "deadband": max(0.0, deadband),
            "delay_ticks": max(0.0, delay),
            "beta0": float(rng.uniform(-0.05, 0.05)), "hanging0": math.pi + float(rng.uniform(-0.1, 0.1))}


def _on_rig(config: Config, drawn: dict[str, Any], initial: tuple[float, float, float, float]) -> Config:
    config = with_sim_driver(config, initial_state=initial)
    sim = config.driver.settings
    truth = dataclasses.replace(config.plant, **drawn["plant"])
    drawn_sim = validate(driver_config_class("sim"), {"friction": {"arm_coulomb": drawn["arm_coulomb"]},
                                                      "amplifier": {"deadband": drawn["deadband"]}}, "driver.sim")
    # the drawn delay as the sim has it: whole periods on the readings, the rest on the write (the
    # input's own sim settings, a commissioned rig's truth, are not what the check may know)
    whole = int(math.floor(drawn.get("delay_ticks", 0.0)))
    sim = dataclasses.replace(sim, plant=truth, faults=(), pushes=(), realtime=False, disturbance=None,
                              friction=drawn_sim.friction, amplifier=drawn_sim.amplifier, delay_ticks=whole,
                              io_delay_s=(drawn.get("delay_ticks", 0.0) - whole) * config.period_s)
    return dataclasses.replace(config, driver=dataclasses.replace(config.driver, sections={"sim": sim}))


def run_check_sample(spec: CheckSpec, index: int) -> dict[str, Any]:
    """Draw sample `index`, run the balance (and the swing-up), and say whether it passed."""
    drawn = draw(spec, index)
    moves = (Step(at=1.5, amplitude=MOVE_RAD), Step(at=4.5, amplitude=-MOVE_RAD))
    balance_cfg = dataclasses.replace(
        spec.config, controller=dataclasses.replace(spec.config.controller, swing_up=None),
        reference=dataclasses.replace(spec.config.reference, steps=moves))
    balance = run_simulation(_on_rig(balance_cfg, drawn, (0.0, drawn["beta0"], 0.0, 0.0)), duration=BALANCE_S)
    balanced = not balance["fell"] and balance["fault"] is None
    swung: Optional[bool] = None
    swing_s = None
    if spec.swing_up:
        swing_cfg = dataclasses.replace(spec.config, reference=dataclasses.replace(spec.config.reference, steps=()))
        swing = run_simulation(_on_rig(swing_cfg, drawn, (0.0, drawn["hanging0"], 0.0, 0.0)), duration=SWING_S)
        swing_s = swing["swing_up_s"]
        swung = (swing_s is not None and swing_s <= SWING_GOAL_S and not swing["fault_latched"]
                 and swing["state_before_stop"] == "balancing")
    return {"index": index, **drawn, "balanced": balanced, "max_abs_beta": balance["max_abs_beta"],
            "fault": balance["fault"], "swung_up": swung, "swing_up_s": swing_s,
            "passed": balanced and swung is not False}


def passed_fraction(samples: list[dict[str, Any]]) -> float:
    return sum(1 for s in samples if s["passed"]) / len(samples) if samples else 0.0
