"""Benchmark: the frozen-encoder rule's detection time and its margin against false trips.

Detection: a `frozen_encoder` fault injected at many moments of the paper's 40-s schedule; for
each, how long until the supervisor faults, and how far the true pendulum had gone by then.
Margin: hours of normal balancing on the lockstep sim (the paper's schedule repeated, with and
without a disturbance, several seeds, no sensor noise: with noise the reading changes every
tick and no count ever stands still), recording the longest stretch in which the pendulum
count stood still while balancing. Prints one JSON object.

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


def sim_with(config, **changes):
    sim = dataclasses.replace(with_sim_driver(config).driver.settings, **changes)
    return dataclasses.replace(config, driver=dataclasses.replace(config.driver, kind="sim",
                                                                  sections={"sim": sim}))


def detection(config, at: float) -> dict:
    """Freeze both readings at `at`; when does the fault come, how far had the pendulum gone."""
    from hal.sim.config import FaultConfig  # the benchmark may reach into the sim; the daemon may not

    truth: list[tuple[float, float]] = []

    class Probe:
        def poll(self, loop) -> None:
            truth.append((loop.t, loop.driver.ground_truth()[1]))

    s = build_session(sim_with(config, faults=(FaultConfig(at=at, kind="frozen_encoder"),)), VirtualClock(),
                      engage_at_once=True, services=[Probe()])
    s.run(at + 2.0)
    sup = s.loop.supervisor
    t_fault = sup.first.t if sup.first is not None else None
    beta_at_fault = next((abs(b) for t, b in truth if t_fault is not None and t >= t_fault - 1e-9), None)
    crossed = next((t for t, b in truth if t >= at and abs(b) > config.limits.pendulum_angle), None)
    return {"at": at, "kind": sup.first.kind.key if sup.first else None,
            "detected_after_s": None if t_fault is None else round(t_fault - at, 4),
            "true_abs_beta_at_detection": beta_at_fault,
            "true_beta_past_fall_limit_after_s": None if crossed is None else round(crossed - at, 4)}


def longest_hold(config, seconds: float) -> dict:
    """The longest stretches in which the pendulum count, and both counts, stood still while balancing."""
    state = {"prev": None, "since": 0.0, "longest": 0.0, "both_since": 0.0, "both_longest": 0.0}

    class Hold:
        def poll(self, loop) -> None:
            if loop.supervisor.state != "balancing":
                state["prev"] = None
                return
            prev = state["prev"]
            if prev is None or loop.beta != prev[1]:
                state["since"] = loop.t
            if prev is None or loop.beta != prev[1] or loop.alpha != prev[0]:
                state["both_since"] = loop.t
            state["longest"] = max(state["longest"], loop.t - state["since"])
            state["both_longest"] = max(state["both_longest"], loop.t - state["both_since"])
            state["prev"] = (loop.alpha, loop.beta)

    lim = dataclasses.replace(config.limits, frozen_time=1e9)  # measure the holds, do not trip on them
    s = build_session(dataclasses.replace(config, limits=lim), VirtualClock(), engage_at_once=True,
                      services=[Hold()])
    s.run(seconds)
    return {"longest_hold_s": round(state["longest"], 4), "longest_both_held_s": round(state["both_longest"], 4),
            "fault": s.loop.supervisor.first_fault}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, default=2.0, help="simulated hours per margin case")
    args = ap.parse_args()
    from hal.sim.config import DisturbanceConfig

    base = load_config(PAPER_SIM)
    started = time.perf_counter()
    detections = [detection(base, at) for at in (2.0, 3.3, 5.7, 10.2, 11.1, 15.05, 21.5, 25.0, 33.3, 38.0)]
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
    }
    margins = {name: longest_hold(cfg, seconds) for name, cfg in cases.items()}
    frozen_time = base.limits.frozen_time
    longest = max(m["longest_hold_s"] for m in margins.values())
    detected = [d["detected_after_s"] for d in detections if d["detected_after_s"] is not None]
    print(json.dumps({
        "benchmark": "frozen_encoder",
        "limits.frozen_time_s": frozen_time,
        "detections": detections,
        "detected_after_s_max": max(detected) if detected else None,
        "true_abs_beta_at_detection_max": max(d["true_abs_beta_at_detection"] or 0.0 for d in detections),
        "all_detected_before_the_fall_limit": all(
            d["true_beta_past_fall_limit_after_s"] is None or d["detected_after_s"] is not None
            and d["detected_after_s"] < d["true_beta_past_fall_limit_after_s"] for d in detections),
        "simulated_hours_per_case": args.hours,
        "margins": margins,
        "longest_normal_hold_s": longest,
        "margin_ratio_frozen_time_over_longest_hold": frozen_time / longest if longest else None,
        "wall_s": round(time.perf_counter() - started, 1),
    }, indent=2))


if __name__ == "__main__":
    main()
