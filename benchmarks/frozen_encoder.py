"""Benchmark: the frozen-encoder rules' detection times and their margins against false trips.

Detection: a `frozen_pendulum_encoder` fault (the pendulum count stands still, the arm counts on)
and a `frozen_encoder` fault (both stand still) injected at many moments of the paper's 40-s
schedule; for each, how long until the supervisor faults, and how far the true pendulum had
gone by then. Margin: hours of normal balancing on the lockstep sim with every rule active (the
paper's schedule repeated, with and without a disturbance, several seeds, a true plant 10 % off
the design, no sensor noise: with noise the reading changes every tick and no count ever stands
still), every rule armed: a frozen-encoder fault there is a false trip; beside it the longest
stretch in which the pendulum count stood still and the largest model residual
(`limits.frozen_residual`). Prints one JSON object.

    python benchmarks/frozen_encoder.py [--hours 2]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from rip_daemon.config import load_config  # noqa: E402
from rip_daemon.run.clock import VirtualClock  # noqa: E402
from rip_daemon.run.session import build_session, with_sim_driver  # noqa: E402

PAPER_SIM = REPO / "config" / "paper-sim.yaml"
MODEL_ERROR = ("arm_mass", "pendulum_mass", "arm_length", "pendulum_length", "arm_friction",
               "pendulum_damping", "torque_constant", "back_emf_constant", "armature_resistance")


def sim_with(config, **changes):
    sim = dataclasses.replace(with_sim_driver(config).driver.settings, **changes)
    return dataclasses.replace(config, driver=dataclasses.replace(config.driver, kind="sim",
                                                                  sections={"sim": sim}))


FREEZE_AT = (0.7, 2.0, 3.3, 5.7, 7.7, 10.2, 11.1, 15.05, 18.0, 21.5, 25.0, 27.2, 33.3, 36.6, 38.0)


def detection(config, at: float, kind: str) -> dict:
    """Freeze the reading(s) at `at`; when does the fault come, how far had the pendulum gone."""
    from hal.sim.config import FaultConfig  # the benchmark may reach into the sim; the daemon may not

    truth: list[tuple[float, float]] = []

    class Probe:
        def poll(self, loop) -> None:
            truth.append((loop.t, loop.driver.ground_truth()[1]))

    s = build_session(sim_with(config, faults=(FaultConfig(at=at, kind=kind),)), VirtualClock(),
                      engage_at_once=True, services=[Probe()])
    s.run(at + 2.0)
    sup = s.loop.supervisor
    t_fault = sup.first.t if sup.first is not None else None
    beta_at_fault = next((abs(b) for t, b in truth if t_fault is not None and t >= t_fault - 1e-9), None)
    crossed = next((t for t, b in truth if t >= at and abs(b) > config.limits.pendulum_angle), None)
    at_freeze = next((b for t, b in truth if t >= at - 1e-9), None)
    later = next((b for t, b in truth if t >= at + 0.3 - 1e-9), None)
    return {"at": at, "fault": sup.first.kind.key if sup.first else None,
            "by_model": bool(sup.first and "arm's motion" in sup.first.reason),
            "detected_after_s": None if t_fault is None else round(t_fault - at, 4),
            "true_abs_beta_at_detection": beta_at_fault,
            "true_beta_past_fall_limit_after_s": None if crossed is None else round(crossed - at, 4),
            "true_beta_moved_in_0.3_s": None if later is None or at_freeze is None else abs(later - at_freeze)}


def margin(config, seconds: float) -> dict:
    """Normal balancing with every rule armed: any frozen-encoder fault is a false trip. Measured
    beside it: how long the pendulum count (and both counts) stood still, and the largest model
    residual (a copy of the check, restarted where the count changes)."""
    from rip_daemon.run.session import _pendulum_check

    state = {"prev": None, "since": 0.0, "longest": 0.0, "both_since": 0.0, "both_longest": 0.0,
             "residual": 0.0, "balanced_ticks": 0}
    check = None

    class Hold:
        def poll(self, loop) -> None:
            if loop.supervisor.state != "balancing":
                state["prev"] = None
                return
            state["balanced_ticks"] += 1
            prev = state["prev"]
            if prev is None or loop.beta != prev[1]:
                state["since"] = loop.t
                check.restart(loop.alpha, loop.beta)
            else:
                state["residual"] = max(state["residual"], check.add(loop.alpha))
            if prev is None or loop.beta != prev[1] or loop.alpha != prev[0]:
                state["both_since"] = loop.t
            state["longest"] = max(state["longest"], loop.t - state["since"])
            state["both_longest"] = max(state["both_longest"], loop.t - state["both_since"])
            state["prev"] = (loop.alpha, loop.beta)

    s = build_session(config, VirtualClock(), engage_at_once=True, services=[Hold()])
    check = _pendulum_check(s.design, config)
    s.run(seconds)
    first = s.loop.supervisor.first
    return {"balanced_s": round(state["balanced_ticks"] * config.period_s, 1),
            "longest_hold_s": round(state["longest"], 4), "longest_both_held_s": round(state["both_longest"], 4),
            "largest_residual_rad": round(state["residual"], 6),
            "false_trip": bool(first and first.kind.key == "frozen_encoder"),
            "fault": first.reason if first else None}


def off_by(plant, signs: dict) -> object:
    """The design's plant with some parameters 10 % off (the simulated rig's truth)."""
    return dataclasses.replace(plant, **{k: getattr(plant, k) * (1.0 + 0.1 * v) for k, v in signs.items()})


def summary(detections: list) -> dict:
    detected = [d["detected_after_s"] for d in detections if d["detected_after_s"] is not None]
    return {
        "detected_after_s_max": max(detected) if len(detected) == len(detections) else None,
        "detected_within_0.3_s": sum(1 for d in detected if d <= 0.3 + 1e-9),
        "cases": len(detections),
        "true_abs_beta_at_detection_max": max(d["true_abs_beta_at_detection"] or 0.0 for d in detections),
        "all_detected_before_the_fall_limit": all(
            d["true_beta_past_fall_limit_after_s"] is None or d["detected_after_s"] is not None
            and d["detected_after_s"] < d["true_beta_past_fall_limit_after_s"] for d in detections),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, default=2.0, help="simulated hours per margin case")
    args = ap.parse_args()
    from hal.sim.config import DisturbanceConfig

    base = load_config(PAPER_SIM)
    started = time.perf_counter()
    detections = {kind: [detection(base, at, kind) for at in FREEZE_AT]
                  for kind in ("frozen_pendulum_encoder", "frozen_encoder")}
    steps = base.reference.steps
    repeated = []
    seconds = args.hours * 3600.0
    for k in range(int(seconds // 40.0) + 1):  # the 40-s schedule again and again: steps and returns
        repeated += [dataclasses.replace(s, at=s.at + 40.0 * k) for s in steps]
        repeated.append(dataclasses.replace(steps[0], at=40.0 * k + 39.0, amplitude=-sum(x.amplitude for x in steps)))
    schedule = dataclasses.replace(base, reference=dataclasses.replace(base.reference, steps=tuple(repeated)))
    cases = {
        "schedule, seed 0": sim_with(schedule),
        "schedule, random 0.5 V at 10 Hz": sim_with(schedule, disturbance=DisturbanceConfig("random", 0.5, 10.0)),
        "schedule, random 0.5 V at 10 Hz, seed 7": sim_with(schedule, seed=7,
                                                            disturbance=DisturbanceConfig("random", 0.5, 10.0)),
        "schedule, sine 1.5 V at 1 Hz": sim_with(schedule, disturbance=DisturbanceConfig("sine", 1.5, 1.0)),
        "schedule, random 0.3 V, true plant +10 %": sim_with(
            schedule, disturbance=DisturbanceConfig("random", 0.3, 10.0),
            plant=off_by(base.plant, {k: 1 for k in MODEL_ERROR})),
        "schedule, random 0.3 V, true plant +/-10 %": sim_with(
            schedule, disturbance=DisturbanceConfig("random", 0.3, 10.0),
            plant=off_by(base.plant, {k: (-1) ** i for i, k in enumerate(MODEL_ERROR)})),
        "schedule, random 0.5 V, pendulum zero 0.02 rad off": sim_with(
            schedule, disturbance=DisturbanceConfig("random", 0.5, 10.0), pendulum_offset=0.02),
    }
    margins = {name: margin(cfg, seconds) for name, cfg in cases.items()}
    lim = base.limits
    longest = max(m["longest_hold_s"] for m in margins.values())
    residual = max(m["largest_residual_rad"] for m in margins.values())
    print(json.dumps({
        "benchmark": "frozen_encoder",
        "limits.frozen_time_s": lim.frozen_time,
        "limits.frozen_residual_rad": lim.frozen_residual,
        "detections": detections,
        "summary": {kind: summary(d) for kind, d in detections.items()},
        "simulated_hours_per_case": args.hours,
        "margins": margins,
        "false_trips": sum(m["false_trip"] for m in margins.values()),
        "balanced_hours": round(sum(m["balanced_s"] for m in margins.values()) / 3600.0, 3),
        "longest_normal_hold_s": longest,
        "margin_ratio_frozen_time_over_longest_hold": lim.frozen_time / longest if longest else None,
        "largest_normal_residual_rad": residual,
        "margin_ratio_frozen_residual_over_largest": lim.frozen_residual / residual if residual else None,
        "wall_s": round(time.perf_counter() - started, 1),
    }, indent=2))


if __name__ == "__main__":
    main()
