"""Benchmark: swing-up, catch and recovery on realistic simulated rigs (issue 11 section 1).

Each trial draws a true rig within +/-10 % of config/swing-up-sim.yaml in every plant parameter
but gravity (its pendulum damping 5e-5 N m s/rad), with that config's 0.003 N m arm Coulomb
friction and 0.65 V deadband, and a pendulum hanging at rest within 0.1 rad of the bottom. The
controller is designed from the nominal plant. Lockstep sim, 2048-count encoders, the daemon's
own loop.

- Swing-up: balanced means |beta| < 0.05 rad (true angle) held for 2 s; the goal is that this
  hold begins within 5 s of the start, with the driver's output within limits.voltage and the
  true arm within limits.arm_angle throughout, in at least 19 of 20 trials.
- Recovery: the same rig pushed (0.02 N m on the pendulum for 0.1 s, at 6 s; and, apart, a hard
  push of -0.03 N m for 0.3 s that sends it over the top fast) must be balanced again within 8 s
  of the push, without a latched fault. The goal is the ordinary push; the hard one is a stress
  test reported beside it.

The swing-up gains in the config were tuned on the rigs of seed 7; the default seed here is
another one, so the figure is not measured on the rigs it was tuned on. Prints JSON.

    python benchmarks/swing_up.py [--trials 20] [--seed 2026]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from pathlib import Path
from typing import Any, Optional

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from hal.sim.config import PushConfig  # noqa: E402
from rip_daemon.config import Config, load_config  # noqa: E402
from rip_daemon.robustness.sampling import VARIED  # noqa: E402
from rip_daemon.run.clock import VirtualClock  # noqa: E402
from rip_daemon.run.session import build_session, with_sim_driver  # noqa: E402
from rip_daemon.safety.faults import State  # noqa: E402

CONFIG = REPO / "config" / "swing-up-sim.yaml"
BALANCED_RAD, HOLD_S = 0.05, 2.0
SWING_GOAL_S, RECOVER_GOAL_S = 5.0, 8.0
PUSH = PushConfig(at=6.0, torque=0.02, duration=0.1)
HARD_PUSH = PushConfig(at=6.0, torque=-0.03, duration=0.3)  # sends it over the top, fast: the catch must wait


def rig(base: Config, seed: int, index: int) -> tuple[Config, dict[str, Any]]:
    """Trial `index`'s config: a true plant within +/-10 %, hanging within 0.1 rad of the bottom."""
    rng = np.random.default_rng([seed, index])
    deviation = {k: float(rng.uniform(-0.1, 0.1)) for k in VARIED}
    truth = dataclasses.replace(base.plant, **{k: getattr(base.plant, k) * (1.0 + d) for k, d in deviation.items()})
    beta0 = math.pi + float(rng.uniform(-0.1, 0.1))
    config = with_sim_driver(base, initial_state=(0.0, beta0, 0.0, 0.0))
    sim = dataclasses.replace(config.driver.settings, plant=truth)
    config = dataclasses.replace(config, driver=dataclasses.replace(config.driver, sections={"sim": sim}))
    return config, {"beta0": beta0, "deviation": deviation}


def with_push(config: Config, push: PushConfig = PUSH) -> Config:
    sim = dataclasses.replace(config.driver.settings, pushes=(push,))
    return dataclasses.replace(config, driver=dataclasses.replace(config.driver, sections={"sim": sim}))


def run(config: Config, seconds: float) -> dict[str, Any]:
    """Run in lockstep, recording the device side: the true state and the driver's output."""
    rows: list[tuple[float, float, float, float, State]] = []

    class Probe:
        def poll(self, loop) -> None:
            x = loop.driver.ground_truth()
            rows.append((loop.t, x[0], math.remainder(x[1], 2.0 * math.pi), loop.driver.output_voltage,
                         loop.supervisor.state))

    session = build_session(config, VirtualClock(), engage_at_once=True, services=[Probe()])
    session.run(seconds)
    sup = session.loop.supervisor
    return {"rows": rows, "catch_s": sup.first_catch_t, "catches": sup.catches, "falls": sup.falls,
            "fault": sup.first_fault, "latched_fault": sup.fault_reason if sup.latched else None}


def balanced_from(rows: list, period: float, after: float = 0.0) -> Optional[float]:
    """The start of the first HOLD_S window at or after `after` with |beta| < BALANCED_RAD."""
    need = int(round(HOLD_S / period))
    count, start = 0, None
    for t, _alpha, beta, _u, _state in rows:
        if t < after - 1e-9:
            continue
        if abs(beta) < BALANCED_RAD:
            if count == 0:
                start = t
            count += 1
            if count >= need:
                return start
        else:
            count = 0
    return None


def recovery(config: Config, push: PushConfig) -> dict[str, Any]:
    """The rig pushed at `push.at`: knocked over, then balanced again within RECOVER_GOAL_S?"""
    limits, period = config.limits, config.period_s
    pushed = run(with_push(config, push), push.at + RECOVER_GOAL_S + HOLD_S + 1.0)
    prows = pushed["rows"]
    fell_at = next((r[0] for r in prows if r[0] >= push.at and abs(r[2]) > limits.pendulum_angle), None)
    back_at = balanced_from(prows, period, after=fell_at) if fell_at is not None else None
    recovered_s = back_at - push.at if back_at is not None else None
    p_max_u = max(abs(r[3]) for r in prows)
    p_max_arm = max(abs(r[1]) for r in prows)
    ok = (fell_at is not None and recovered_s is not None and recovered_s <= RECOVER_GOAL_S
          and p_max_u <= limits.voltage and p_max_arm < limits.arm_angle and pushed["latched_fault"] is None)
    return {"push": dataclasses.asdict(push), "knocked_over": fell_at is not None,
            "balanced_again_after_push_s": recovered_s, "falls": pushed["falls"], "catches": pushed["catches"],
            "max_abs_u_v": round(p_max_u, 3), "max_abs_arm_rad": round(p_max_arm, 3),
            "first_fault": pushed["fault"], "latched_fault": pushed["latched_fault"], "goal_met": ok}


def trial(base: Config, seed: int, index: int) -> dict[str, Any]:
    config, drawn = rig(base, seed, index)
    period, limits = config.period_s, config.limits
    swing = run(config, 8.0)
    rows = swing["rows"]
    balanced_at = balanced_from(rows, period)
    until = balanced_at if balanced_at is not None else rows[-1][0]
    pumping = [r for r in rows if r[0] <= until]
    max_u = max(abs(r[3]) for r in rows)
    max_arm = max(abs(r[1]) for r in rows)
    after_catch = [abs(r[2]) for r in rows if swing["catch_s"] is not None and r[0] >= swing["catch_s"]]
    swing_ok = (balanced_at is not None and balanced_at <= SWING_GOAL_S + 1e-9 and max_u <= limits.voltage
                and max_arm < limits.arm_angle and swing["fault"] is None)

    push_results = {name: recovery(config, push) for name, push in (("push", PUSH), ("hard_push", HARD_PUSH))}
    return {
        "index": index, "beta0": round(drawn["beta0"], 4),
        "catch_s": swing["catch_s"], "balanced_at_s": balanced_at, "catches": swing["catches"],
        "arm_travel_rad": round(max(abs(r[1]) for r in pumping), 3), "max_abs_arm_rad": round(max_arm, 3),
        "max_abs_u_v": round(max_u, 3), "fault": swing["fault"], "swing_up_goal_met": swing_ok,
        "max_abs_beta_after_catch": round(max(after_catch), 3) if after_catch else None,
        **push_results,
    }


def spread(values: list[float]) -> Optional[dict[str, float]]:
    if not values:
        return None
    a = np.asarray(values, dtype=float)
    return {k: round(float(v), 3) for k, v in
            (("min", a.min()), ("p50", np.percentile(a, 50)), ("p95", np.percentile(a, 95)), ("max", a.max()))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--seed", type=int, default=2026)
    args = ap.parse_args()
    base = load_config(CONFIG)
    started = time.perf_counter()
    trials = []
    for i in range(args.trials):
        trials.append(trial(base, args.seed, i))
        t = trials[-1]
        print(f"trial {i + 1}/{args.trials}: balanced at {t['balanced_at_s']} s, after the push "
              f"{t['push']['balanced_again_after_push_s']} s, after the hard push "
              f"{t['hard_push']['balanced_again_after_push_s']} s", file=sys.stderr)
    swung = sum(t["swing_up_goal_met"] for t in trials)
    recovered = sum(t["push"]["goal_met"] for t in trials)
    recovered_hard = sum(t["hard_push"]["goal_met"] for t in trials)
    print(json.dumps({
        "benchmark": "swing_up", "config": str(CONFIG.relative_to(REPO)), "trials": args.trials, "seed": args.seed,
        "criteria": {"balanced": f"|beta| < {BALANCED_RAD} rad held {HOLD_S} s", "swing_up_within_s": SWING_GOAL_S,
                     "recover_within_s": RECOVER_GOAL_S, "push": dataclasses.asdict(PUSH),
                     "hard_push": dataclasses.asdict(HARD_PUSH)},
        "swing_up_goal_met": swung, "recovered_after_push": recovered, "recovered_after_hard_push": recovered_hard,
        "catch_s": spread([t["catch_s"] for t in trials if t["catch_s"] is not None]),
        "balanced_at_s": spread([t["balanced_at_s"] for t in trials if t["balanced_at_s"] is not None]),
        "arm_travel_rad": spread([t["arm_travel_rad"] for t in trials]),
        "recovery_s": spread([t["push"]["balanced_again_after_push_s"] for t in trials
                              if t["push"]["balanced_again_after_push_s"] is not None]),
        "hard_push_recovery_s": spread([t["hard_push"]["balanced_again_after_push_s"] for t in trials
                                        if t["hard_push"]["balanced_again_after_push_s"] is not None]),
        # the goal: swing-up in 19 of 20, and back up after every (ordinary) push; the hard
        # push is a stress test beyond it, reported, not part of the goal
        "meets_goal": swung >= round(0.95 * args.trials) and recovered == args.trials,
        "wall_s": round(time.perf_counter() - started, 1),
        "runs": trials,
    }, indent=2))


if __name__ == "__main__":
    main()
