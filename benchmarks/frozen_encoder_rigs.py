"""Benchmark: the frozen-pendulum-encoder rules on rigs drawn from a family, frictional and ideal.

Frictional rigs: config/friction-sim.yaml's law (its compensation, designed from its nominal
plant) on a true rig within +/-10 % of that plant in every parameter but gravity, with arm
Coulomb friction and the amplifier deadband each within +/-40 % of the config's sim values
(0.003 N m, 0.65 V) and arm stiction 1-1.5x that rig's Coulomb friction. Ideal rigs:
config/paper-sim.yaml's plain LQR on a true plant within +/-10 %, no friction. Both start upright
within 0.02 rad, lockstep sim, 2048-count encoders, no noise (with noise no count ever stands
still), the daemon's own loop with every rule armed, and run holds and 0.5 rad steps: the arm's
reference moves by +0.5 rad at 0 s, back at 5 s, and so on every 5 s.

- False trips: each rig for `--seconds` (30 s), and the margin runs, `--margin-minutes` of the
  same schedule on each rig: any frozen-encoder fault is a false trip with a working encoder.
  Beside it the longest pendulum-count hold, and the longest with the arm still through it.
- Detection: the pendulum count frozen (`frozen_pendulum_encoder`, the sim's fault) at
  `--moments` moments per rig drawn in 1-29 s; how long until the fault, which rule, how far the
  true pendulum had gone, and when the arm's count first changed after the freeze (on a stuck arm
  no rule that only watches can see the freeze before then; the breakaway probe,
  `limits.stuck_arm_probe`, makes it move: docs/design.md). Beside it, both counts frozen
  (`frozen_encoder`, a DAQ returning one stale sample) at each rig's first moment.

Every rig and moment comes from numpy's generator seeded by (seed, rig index[, 1]); each
`--seed` is a separate set, reported apart and pooled. Prints one JSON object.

    python benchmarks/frozen_encoder_rigs.py [--seed 1 --seed 2] [--rigs 20] [--moments 3]
                                             [--seconds 30] [--margin-minutes 3] [--stuck-arm-probe S]
                                             [--old-rule]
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

from hal.sim.config import AmplifierConfig, FaultConfig, FrictionConfig  # noqa: E402
from rip_daemon.config import Config, load_config  # noqa: E402
from rip_daemon.control.reference import Step  # noqa: E402
from rip_daemon.robustness.sampling import VARIED  # noqa: E402
from rip_daemon.run.clock import VirtualClock  # noqa: E402
from rip_daemon.run.session import build_session, with_sim_driver  # noqa: E402

FRICTION_SIM = REPO / "config" / "friction-sim.yaml"
PAPER_SIM = REPO / "config" / "paper-sim.yaml"
COULOMB_NM, DEADBAND_V = 0.003, 0.65  # config/friction-sim.yaml's driver.sim values
PLANT_SPREAD, FRICTION_SPREAD, STICTION_RATIO = 0.10, 0.40, (1.0, 1.5)
STEP_RAD, STEP_EVERY_S = 0.5, 5.0
INITIAL_BETA_RAD = 0.02
FREEZE_WINDOW = (1.0, 29.0)  # s: the freeze moments are drawn in here
RUN_PAST_FREEZE_S = 2.0


def schedule(seconds: float) -> tuple[Step, ...]:
    """Holds and 0.5 rad steps: +0.5 rad at 0 s, back at 5 s, and so on through `seconds`."""
    return tuple(Step(at=STEP_EVERY_S * k, amplitude=STEP_RAD if k % 2 == 0 else -STEP_RAD)
                 for k in range(int(seconds // STEP_EVERY_S) + 1))


def rig(base: Config, seed: int, index: int, frictional: bool, seconds: float) -> tuple[Config, dict[str, Any]]:
    """Rig `index` of seed `seed`'s set: its config (the law designed from `base`'s plant) and its truth."""
    rng = np.random.default_rng([seed, index])
    deviation = {k: float(rng.uniform(-PLANT_SPREAD, PLANT_SPREAD)) for k in VARIED}
    truth = dataclasses.replace(base.plant, **{k: getattr(base.plant, k) * (1.0 + d) for k, d in deviation.items()})
    beta0 = float(rng.uniform(-INITIAL_BETA_RAD, INITIAL_BETA_RAD))
    config = with_sim_driver(base, initial_state=(0.0, beta0, 0.0, 0.0))
    changes: dict[str, Any] = {"plant": truth, "noise_std": 0.0}
    info: dict[str, Any] = {"index": index, "beta0_rad": beta0, "plant_deviation": deviation}
    if frictional:
        coulomb = COULOMB_NM * (1.0 + float(rng.uniform(-FRICTION_SPREAD, FRICTION_SPREAD)))
        deadband = DEADBAND_V * (1.0 + float(rng.uniform(-FRICTION_SPREAD, FRICTION_SPREAD)))
        stiction = coulomb * float(rng.uniform(*STICTION_RATIO))
        changes["friction"] = FrictionConfig(arm_coulomb=coulomb, arm_stiction=stiction)
        changes["amplifier"] = AmplifierConfig(deadband=deadband)
        info.update(arm_coulomb_Nm=coulomb, arm_stiction_Nm=stiction, deadband_V=deadband)
    sim = dataclasses.replace(config.driver.settings, **changes)
    config = dataclasses.replace(config, driver=dataclasses.replace(config.driver, sections={"sim": sim}),
                                 reference=dataclasses.replace(config.reference, steps=schedule(seconds)))
    return config, info


def with_freeze(config: Config, at: float, kind: str = "frozen_pendulum_encoder") -> Config:
    sim = dataclasses.replace(config.driver.settings, faults=(FaultConfig(at=at, kind=kind),))
    return dataclasses.replace(config, driver=dataclasses.replace(config.driver, sections={"sim": sim}))


class Holds:
    """While balancing: the longest pendulum-count hold, and the longest with the arm count still too."""

    def __init__(self) -> None:
        self.prev: Optional[tuple[float, float]] = None
        self.since = self.both_since = 0.0
        self.longest = self.longest_both = 0.0
        self.balanced_ticks = 0

    def poll(self, loop) -> None:
        if loop.supervisor.state != "balancing":
            self.prev = None
            return
        self.balanced_ticks += 1
        prev = self.prev
        if prev is None or loop.beta != prev[1]:
            self.since = loop.t
        if prev is None or loop.beta != prev[1] or loop.alpha != prev[0]:
            self.both_since = loop.t
        self.longest = max(self.longest, loop.t - self.since)
        self.longest_both = max(self.longest_both, loop.t - self.both_since)
        self.prev = (loop.alpha, loop.beta)


def normal_run(config: Config, seconds: float) -> dict[str, Any]:
    """A working encoder: a frozen-encoder fault here is a false trip."""
    holds = Holds()
    s = build_session(config, VirtualClock(), engage_at_once=True, services=[holds])
    s.run(seconds)
    first = s.loop.supervisor.first
    return {"balanced_s": round(holds.balanced_ticks * config.period_s, 2),
            "longest_hold_s": round(holds.longest, 3), "longest_both_held_s": round(holds.longest_both, 3),
            "false_trip": bool(first and first.kind.key == "frozen_encoder"),
            "stuck_arm_probes": s.loop.supervisor.stuck_arm_probes,
            "fault": first.reason if first else None}


def detection(config: Config, at: float, kind: str = "frozen_pendulum_encoder") -> dict[str, Any]:
    """The pendulum count (`kind` frozen_encoder: both counts) frozen at `at`: when and by which
    rule the fault came, the truth then."""
    rows: list[tuple[float, float, float, float]] = []  # t, alpha read, true beta, the motor's voltage

    class Probe:
        def poll(self, loop) -> None:
            rows.append((loop.t, loop.alpha, loop.driver.ground_truth()[1], loop.driver.applied_voltage))

    s = build_session(with_freeze(config, at, kind), VirtualClock(), engage_at_once=True, services=[Probe()])
    s.run(at + RUN_PAST_FREEZE_S)
    first = s.loop.supervisor.first
    t_fault = first.t if first is not None and first.kind.key == "frozen_encoder" else None
    after = [r for r in rows if r[0] >= at - 1e-9]
    alpha_at = after[0][1] if after else math.nan
    arm_moved = next((r[0] - at for r in after if r[1] != alpha_at), None) if kind != "frozen_encoder" else None
    limit = config.limits.pendulum_angle
    crossed = next((r[0] - at for r in after if abs(r[2]) > limit), None)
    beta_then = next((abs(r[2]) for r in after if t_fault is not None and r[0] >= t_fault - 1e-9), None)
    blind = [abs(r[3]) for r in after if t_fault is None or r[0] < t_fault - 1e-9]
    reason = first.reason if first is not None else None
    rule = None if t_fault is None else ("model" if "arm's motion" in reason else
                                         "stuck-arm limit" if "balanced pendulum on an arm" in reason else
                                         "arm count" if "arm count" in reason else "count")
    return {"at": at, "detected_after_s": None if t_fault is None else round(t_fault - at, 3), "rule": rule,
            "fault": reason if t_fault is None else None,
            "arm_count_changed_after_s": None if arm_moved is None else round(arm_moved, 3),
            "true_abs_beta_at_detection": None if beta_then is None else round(beta_then, 4),
            "true_beta_past_fall_limit_after_s": None if crossed is None else round(crossed, 3),
            "motor_abs_V_max_before_detection": round(max(blind), 3) if blind else None}


def distribution(values: list[float]) -> dict[str, Any]:
    if not values:
        return {"n": 0}
    v = np.asarray(values, dtype=float)
    return {"n": len(values), "min": round(float(v.min()), 3), "p50": round(float(np.percentile(v, 50)), 3),
            "p80": round(float(np.percentile(v, 80)), 3), "p95": round(float(np.percentile(v, 95)), 3),
            "max": round(float(v.max()), 3)}


def detection_summary(cases: list[dict]) -> dict[str, Any]:
    """The latency distribution and the goal (at least 80 % within 0.3 s, every one within 0.5 s)."""
    got = [c["detected_after_s"] for c in cases if c["detected_after_s"] is not None]
    n = len(cases)
    late = [c for c in cases if c["detected_after_s"] is None or c["detected_after_s"] > 0.5 + 1e-9]
    return {
        "freezes": n, "undetected": n - len(got),
        "detected_after_s": distribution(got),
        "within_0.3_s": sum(1 for d in got if d <= 0.3 + 1e-9), "within_0.5_s": sum(1 for d in got if d <= 0.5 + 1e-9),
        "share_within_0.3_s": round(sum(1 for d in got if d <= 0.3 + 1e-9) / n, 3) if n else None,
        "by_rule": {r: sum(1 for c in cases if c["rule"] == r) for r in ("model", "count", "stuck-arm limit", "arm count")},
        "goal_met": bool(n) and len(got) == n and sum(1 for d in got if d <= 0.3 + 1e-9) >= 0.8 * n and not late,
        # the later ones: how long the arm count stood still after the freeze (no rule sees it sooner)
        "later_than_0.5_s": [{"at": c["at"], "rig": c["rig"], "detected_after_s": c["detected_after_s"],
                              "arm_count_changed_after_s": c["arm_count_changed_after_s"],
                              "true_abs_beta_at_detection": c["true_abs_beta_at_detection"],
                              "motor_abs_V_max_before_detection": c["motor_abs_V_max_before_detection"]}
                             for c in late],
        "detected_after_the_arm_moved_s": distribution(
            [c["detected_after_s"] - c["arm_count_changed_after_s"] for c in cases
             if c["detected_after_s"] is not None and c["arm_count_changed_after_s"] is not None]),
        "all_before_the_fall_limit": all(c["true_beta_past_fall_limit_after_s"] is None or (
            c["detected_after_s"] is not None and c["detected_after_s"] < c["true_beta_past_fall_limit_after_s"])
            for c in cases),
    }


def family(base: Config, seed: int, args, frictional: bool) -> dict[str, Any]:
    """One seed's set of rigs: false trips over the schedule, the margin runs (frictional rigs
    only: the ideal ones' are benchmarks/frozen_encoder.py's hours), the detections."""
    rigs, runs, margins, freezes, both = [], [], [], [], []
    margin_s = 60.0 * args.margin_minutes if frictional else 0.0
    for i in range(args.rigs):
        config, info = rig(base, seed, i, frictional, max(args.seconds, margin_s))
        rigs.append(info)
        runs.append({"rig": i, **normal_run(config, args.seconds)})
        if margin_s > args.seconds:
            margins.append({"rig": i, **normal_run(config, margin_s)})
        draw = np.random.default_rng([seed, i, 1])
        moments = sorted(round(float(x), 3) for x in draw.uniform(*FREEZE_WINDOW, args.moments))
        for at in moments:
            freezes.append({"rig": i, **detection(config, at)})
        if moments:  # both counts frozen (a DAQ returning one stale sample), at the first moment
            both.append({"rig": i, **detection(config, moments[0], "frozen_encoder")})
    every = runs + margins
    return {
        "seed": seed, "rigs": rigs,
        "false_trips": sum(r["false_trip"] for r in every),
        "false_trips_in_the_schedule_runs": sum(r["false_trip"] for r in runs),
        "balanced_h": round(sum(r["balanced_s"] for r in every) / 3600.0, 3),
        "stuck_arm_probes": sum(r["stuck_arm_probes"] for r in every),
        "longest_hold_s": max(r["longest_hold_s"] for r in every),
        "longest_both_held_s": max(r["longest_both_held_s"] for r in every),
        "other_faults": [{"rig": r["rig"], "fault": r["fault"]} for r in every if r["fault"] and not r["false_trip"]],
        "runs": runs, "margin_runs": margins,
        "detections": freezes, "detection_summary": detection_summary(freezes),
        "both_frozen": both, "both_frozen_summary": detection_summary(both),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, action="append", help="a set of rigs (again for more; default 1 and 2)")
    ap.add_argument("--rigs", type=int, default=20)
    ap.add_argument("--moments", type=int, default=3, help="freeze moments per rig")
    ap.add_argument("--seconds", type=float, default=30.0, help="s of the schedule per rig for the false trips")
    ap.add_argument("--margin-minutes", type=float, default=3.0,
                    help="simulated minutes per frictional rig for the margin runs")
    ap.add_argument("--stuck-arm-probe", type=float, default=None, metavar="S",
                    help="limits.stuck_arm_probe for both families (default: the configs'; 0: no breakaway probe)")
    ap.add_argument("--old-rule", action="store_true",
                    help="the count rule as before issue 20 (no allowance for a stuck arm), to compare")
    args = ap.parse_args()
    if args.old_rule:  # the benchmark may reach into the session; the daemon has no such switch
        import rip_daemon.run.session as session_module

        session_module._arm_may_stick = lambda config: False
    started = time.perf_counter()
    seeds = args.seed or [1, 2]
    from rip_daemon.safety.still_count import STUCK_E_FOLDS

    out: dict[str, Any] = {"benchmark": "frozen_encoder_rigs", "seeds": seeds, "rigs_per_seed": args.rigs,
                           "freeze_moments_per_rig": args.moments, "schedule_s": args.seconds,
                           "margin_minutes_per_rig": args.margin_minutes,
                           "rule": "old: frozen_time only" if args.old_rule else "stuck-arm allowance",
                           "stuck_e_folds": STUCK_E_FOLDS}
    for name, path, frictional in (("frictional", FRICTION_SIM, True), ("ideal", PAPER_SIM, False)):
        base = load_config(path)
        if args.stuck_arm_probe is not None:
            base = dataclasses.replace(base, limits=dataclasses.replace(base.limits, stuck_arm_probe=args.stuck_arm_probe))
        sets = [family(base, seed, args, frictional) for seed in seeds]
        pooled = [d for s in sets for d in s["detections"]]
        pooled_both = [d for s in sets for d in s["both_frozen"]]
        out[name] = {
            "config": path.name,
            "limits": {"frozen_time_s": base.limits.frozen_time, "frozen_voltage_V": base.limits.frozen_voltage,
                       "frozen_residual_rad": base.limits.frozen_residual, "stuck_arm_probe_s": base.limits.stuck_arm_probe},
            "false_trips": sum(s["false_trips"] for s in sets),
            "balanced_h": round(sum(s["balanced_h"] for s in sets), 3),
            "stuck_arm_probes": sum(s["stuck_arm_probes"] for s in sets),
            "stuck_arm_probes_per_balanced_minute": round(sum(s["stuck_arm_probes"] for s in sets) / max(
                60.0 * sum(s["balanced_h"] for s in sets), 1e-9), 2),
            "longest_hold_s": max(s["longest_hold_s"] for s in sets),
            "longest_both_held_s": max(s["longest_both_held_s"] for s in sets),
            "detection_summary": detection_summary(pooled),
            "both_frozen_summary": detection_summary(pooled_both),
            "by_seed": sets,
        }
    out["wall_s"] = round(time.perf_counter() - started, 1)
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
