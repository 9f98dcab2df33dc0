"""Benchmark: `identify` on simulated rigs whose truth is hidden from it (issue 10 section 3).

For each trial a true plant is drawn 10-30 % away from Table 1 in five parameters (signs and
sizes from the trial's seed), with 0.003 N m arm Coulomb friction and a 0.5 V deadband, all set
in `driver.sim` only. `identify`'s own functions run the experiments through the sim driver and
fit from the config's `plant:` (Table 1) as the guess; only the scoring below reads the truth.
Scores: [A B] relative Frobenius error, Coulomb and deadband errors, and the design from the
identified plant on the true rig against the design from the true plant (balanced, and the
Table 2 integral of x1^2), and how many of the reported 95 % intervals hold the true value. Prints
JSON.

    python benchmarks/identify_sim.py [--trials 3]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import random
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from furuta.linear import linearise  # noqa: E402
from hal import DriverContext, create_driver  # noqa: E402
from hal.sim.config import AmplifierConfig, FrictionConfig  # noqa: E402
from rip_daemon.config import load_config  # noqa: E402
from rip_daemon.identify.experiment import Plan, run_experiments  # noqa: E402
from rip_daemon.identify.fit import fit  # noqa: E402
from rip_daemon.run.clock import VirtualClock  # noqa: E402
from rip_daemon.run.session import with_sim_driver  # noqa: E402
from rip_daemon.run.simulate import run_simulation  # noqa: E402

CHANGED = ("arm_mass", "arm_length", "pendulum_length", "pendulum_damping", "torque_constant", "arm_friction")
COULOMB, DEADBAND = 0.003, 0.5
TABLE2_X0 = (-math.pi / 20, math.pi / 40, 0.0, 0.0)


def hidden_truth(plant, seed: int):
    rng = random.Random(seed)
    names = rng.sample(CHANGED, 5)
    return dataclasses.replace(plant, **{n: getattr(plant, n) * (1 + rng.choice((-1, 1)) * rng.uniform(0.1, 0.3))
                                         for n in names})


def rig_config(config, truth, *, with_effects: bool):
    cfg = with_sim_driver(config, initial_state=(0.0, math.pi, 0.0, 0.0))
    effects = {"friction": FrictionConfig(arm_coulomb=COULOMB), "amplifier": AmplifierConfig(deadband=DEADBAND)}
    sim = dataclasses.replace(cfg.driver.settings, plant=truth, **(effects if with_effects else {}))
    return dataclasses.replace(cfg, driver=dataclasses.replace(cfg.driver, sections={"sim": sim}))


def table2_x1(config, design_plant, rig) -> dict:
    """Design from `design_plant`, run on the true `rig` from Table 2's start, 3 s, no reference."""
    cfg = dataclasses.replace(rig, plant=design_plant, reference=dataclasses.replace(rig.reference, steps=()))
    res = run_simulation(cfg, duration=3.0, initial_state=TABLE2_X0)
    return {"balanced": not res["fell"] and res["fault"] is None, "x1_sq": res["integrals"]["x1_sq"]}


def trial(base, seed: int) -> dict:
    truth = hidden_truth(base.plant, seed)
    rig = rig_config(base, truth, with_effects=True)
    clock = VirtualClock()
    driver = create_driver("sim", rig.driver.settings, DriverContext(clock=clock.now, voltage_limit=3.0,
                                                                     period_s=base.period_s))
    started = time.perf_counter()
    plan = Plan(resonance_rad_s=math.sqrt(1.5 * base.plant.gravity / base.plant.pendulum_length))  # from the guess
    rows = run_experiments(driver, clock.sleep_until, clock.now, base.period_s, plan)
    result = fit([rows], base.plant, base.period_s)  # the guess is Table 1; the truth is not passed
    wall = time.perf_counter() - started
    a, b = linearise(truth)
    a2, b2 = linearise(result.plant)
    ab_err = float(np.linalg.norm(np.hstack([a2 - a, b2 - b])) / np.linalg.norm(np.hstack([a, b])))
    on_rig = {"identified": table2_x1(base, result.plant, rig), "true": table2_x1(base, truth, rig)}
    ideal = rig_config(base, truth, with_effects=False)
    on_plant = {"identified": table2_x1(base, result.plant, ideal), "true": table2_x1(base, truth, ideal)}
    ratio = lambda d: d["identified"]["x1_sq"] / d["true"]["x1_sq"]  # noqa: E731
    true_values = {**{n: getattr(truth, n) for n in CHANGED}, "arm_coulomb": COULOMB, "deadband": DEADBAND}
    covered = {n: bool(result.confidence[n][0] <= v <= result.confidence[n][1]) for n, v in true_values.items()}
    return {
        "seed": seed, "truth_vs_table1": {n: getattr(truth, n) / getattr(base.plant, n) - 1 for n in CHANGED},
        "identified_vs_truth": {n: getattr(result.plant, n) / getattr(truth, n) - 1 for n in CHANGED},
        "ab_relative_error": ab_err, "coulomb": result.arm_coulomb, "coulomb_relative_error": result.arm_coulomb / COULOMB - 1,
        "deadband": result.deadband, "deadband_error_v": result.deadband - DEADBAND,
        "residual_rms": result.residual_rms, "evaluations": result.evaluations, "wall_s": round(wall, 1),
        "interval_holds_truth": covered,
        "table2_on_true_rig": on_rig, "x1_ratio_on_true_rig": ratio(on_rig),
        "table2_on_true_plant_without_friction": on_plant, "x1_ratio_on_true_plant": ratio(on_plant),
        "meets_goal": (ab_err <= 0.03 and abs(result.arm_coulomb / COULOMB - 1) <= 0.15
                       and abs(result.deadband - DEADBAND) <= 0.1 and on_rig["identified"]["balanced"]
                       and abs(ratio(on_rig) - 1) <= 0.1),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=3)
    args = ap.parse_args()
    base = load_config(REPO / "config" / "paper-sim.yaml")
    trials = [trial(base, seed) for seed in range(1, args.trials + 1)]
    held = [v for t in trials for v in t["interval_holds_truth"].values()]
    print(json.dumps({"benchmark": "identify_sim", "coulomb_true": COULOMB, "deadband_true": DEADBAND,
                      "trials": trials, "all_meet_goal": all(t["meets_goal"] for t in trials),
                      "intervals_holding_the_truth": {"held": sum(held), "of": len(held)}}, indent=2))


if __name__ == "__main__":
    main()
