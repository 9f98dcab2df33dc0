"""Benchmark: a full-turn (2 pi) arm move, shaped and fed forward (issue 11 section 2).

On the realistic rig of config/show-sim.yaml (0.003 N m arm friction, 0.65 V deadband, pendulum
damping 5e-5, integral action and compensation on), balancing upright at 0, one step of 2 pi at
t = 0 under each shaping, and the recommended one (the config's) also on 10 rigs within +/-10 %
in every parameter. Per case: the time the true arm takes from 2 % to 98 % of the way, the
largest true |beta|, the largest output the driver wrote (device side), the true arm's error 4 s
after the move ends; all while balancing (a run that falls shows what led up to the fall, and no
time or final error). Goal: 2-98 % in 1.6 s or less, max |beta| < 0.1 rad, |u| <= 10 V, ending
within 0.02 rad. Lockstep sim, the daemon's own loop. Prints JSON.

    python benchmarks/shaping.py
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

from rip_daemon.config import Config, ShapingConfig, load_config  # noqa: E402
from rip_daemon.control.reference import Step  # noqa: E402
from rip_daemon.robustness.sampling import VARIED  # noqa: E402
from rip_daemon.run.clock import VirtualClock  # noqa: E402
from rip_daemon.run.session import build_session, default_controller, with_sim_driver  # noqa: E402
from rip_daemon.safety.faults import State  # noqa: E402

CONFIG = REPO / "config" / "show-sim.yaml"
DISTANCE = 2.0 * math.pi
SETTLE_AFTER_S = 4.0
GOAL = {"t_2_98_s": 1.6, "max_abs_beta_rad": 0.1, "voltage": 10.0, "final_error_rad": 0.02}


class ProfileOnly:
    """The reference profile with nothing fed forward: r moves, the nominal lean, rates and
    voltage stay 0 (the comparison the issue gives, and what feedforward removes)."""

    def __init__(self, inner: Any) -> None:
        self._inner = inner

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)

    def step(self, alpha: float, beta: float, r: float, enabled: bool = True, swinging_up: bool = False,
             nominal: Any = None) -> float:
        return self._inner.step(alpha, beta, r, enabled, swinging_up)


def move_config(base: Config, shaping: ShapingConfig, truth: Optional[dict[str, float]] = None,
                ideal: bool = False) -> Config:
    """The move on the config's rig; `ideal`: no friction, deadband, integral or compensation."""
    reference = dataclasses.replace(base.reference, steps=(Step(at=0.0, amplitude=DISTANCE),), shaping=shaping)
    if ideal:
        base = dataclasses.replace(base, controller=dataclasses.replace(base.controller, integral=None,
                                                                        compensation=None))
    config = with_sim_driver(dataclasses.replace(base, reference=reference), initial_state=(0.0, 0.0, 0.0, 0.0))
    plant = config.driver.settings.plant
    if truth:
        plant = dataclasses.replace(plant, **{k: getattr(plant, k) * (1.0 + d) for k, d in truth.items()})
    sim = dataclasses.replace(config.driver.settings, pushes=(), plant=plant)
    if ideal:
        sim = dataclasses.replace(sim, friction=None, amplifier=None)
    return dataclasses.replace(config, driver=dataclasses.replace(config.driver, sections={"sim": sim}))


def run_move(config: Config, feedforward: bool = True) -> dict[str, Any]:
    rows: list[tuple[float, float, float, float]] = []

    class Probe:
        """The device side, while balancing: what a run does after its fall is not the move's."""

        def poll(self, loop) -> None:
            if loop.supervisor.state is State.BALANCING:
                x = loop.driver.ground_truth()
                rows.append((loop.t, x[0], x[1], loop.driver.output_voltage))

    factory = None if feedforward else (lambda design, limit: ProfileOnly(default_controller(config, design)))
    session = build_session(config, VirtualClock(), engage_at_once=True, services=[Probe()], controller_factory=factory)
    shaped = session.loop.reference.shaped
    move_s = 0.0
    if shaped:
        plan = session.loop.reference._planner(DISTANCE)  # the benchmark may look at the plan; the daemon does not
        move_s = plan.duration_s
    session.run(move_s + SETTLE_AFTER_S)
    t = np.array([r[0] for r in rows])
    alpha = np.array([r[1] for r in rows])
    frac = alpha / DISTANCE
    reached_2, reached_98 = np.flatnonzero(frac >= 0.02), np.flatnonzero(frac >= 0.98)
    t_2_98 = float(t[reached_98[0]] - t[reached_2[0]]) if len(reached_2) and len(reached_98) else None
    sup = session.loop.supervisor
    finished = sup.first is None
    result = {
        "t_2_98_s": round(t_2_98, 3) if t_2_98 is not None and finished else None,
        "max_abs_beta_rad": round(float(np.max(np.abs([math.remainder(r[2], 2 * math.pi) for r in rows]))), 4),
        "max_abs_u_v": round(max(abs(r[3]) for r in rows), 3),
        "overshoot_rad": round(float(max(0.0, np.max(alpha) - DISTANCE)), 4),
        "final_error_rad": round(float(abs(alpha[-1] - DISTANCE)), 4) if finished else None,
        "planned_move_s": round(move_s, 3),
        "fault": sup.first_fault,
    }
    result["meets_goal"] = (sup.first is None and t_2_98 is not None and t_2_98 <= GOAL["t_2_98_s"]
                            and result["max_abs_beta_rad"] < GOAL["max_abs_beta_rad"]
                            and result["max_abs_u_v"] <= GOAL["voltage"]
                            and result["final_error_rad"] <= GOAL["final_error_rad"])
    return result


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rigs", type=int, default=10)
    args = ap.parse_args()
    base = load_config(CONFIG)
    shipped = base.reference.shaping
    started = time.perf_counter()
    cases = {
        "raw step (shaping none)": (ShapingConfig(kind="none"), True),
        "min_jerk 7 rad/s, 10 rad/s^2, fed forward": (dataclasses.replace(shipped, kind="min_jerk"), True),
        "s_curve 7, 12, 200, profile only": (dataclasses.replace(shipped, max_acceleration=12.0), False),
        "s_curve 7, 12, 200, fed forward": (dataclasses.replace(shipped, max_acceleration=12.0), True),
        "s_curve 7, 10, 200, profile only": (shipped, False),
        f"s_curve {shipped.max_velocity:g}, {shipped.max_acceleration:g}, {shipped.max_jerk:g}, fed forward (shipped)":
            (shipped, True),
    }
    results = {"ideal plant, plain LQR, s_curve 7, 12, 200, profile only (the issue's reference)":
               run_move(move_config(base, dataclasses.replace(shipped, max_acceleration=12.0), ideal=True), False)}
    results.update({name: run_move(move_config(base, shaping), ff) for name, (shaping, ff) in cases.items()})
    rigs = []
    for i in range(args.rigs):
        rng = np.random.default_rng([11, i])
        rigs.append(run_move(move_config(base, shipped, {k: float(rng.uniform(-0.1, 0.1)) for k in VARIED})))
    print(json.dumps({
        "benchmark": "shaping", "config": str(CONFIG.relative_to(REPO)), "distance_rad": DISTANCE, "goal": GOAL,
        "cases": results,
        "shipped_on_rigs": {
            "rigs": args.rigs, "meets_goal": sum(r["meets_goal"] for r in rigs),
            "t_2_98_s_max": max((r["t_2_98_s"] or math.inf) for r in rigs),
            "max_abs_beta_rad_max": max(r["max_abs_beta_rad"] for r in rigs),
            "max_abs_u_v_max": max(r["max_abs_u_v"] for r in rigs),
            "final_error_rad_max": max((r["final_error_rad"] if r["final_error_rad"] is not None else math.inf)
                                       for r in rigs),
            "runs": rigs,
        },
        "wall_s": round(time.perf_counter() - started, 1),
    }, indent=2))


if __name__ == "__main__":
    main()
