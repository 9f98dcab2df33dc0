"""Benchmark: holding a setpoint on frictional arms the compensation was not told about (issues 10, 20).

Each case is one control law on one rig, run from >= 10 initial conditions (seeded draws of the
start state; the lockstep sim, 2048-count encoders). A 1 rad step at t = 0, then for each run:
- the largest true arm error over 6-7 s after the step (the hold goal's window, `HOLD_WINDOW`);
- the largest |beta| over the whole run;
- while holding (`CHATTER_WINDOW`, 3-8 s): the RMS of the voltage's part beyond the rig's
  deadband (what reaches the motor, read from the simulated amplifier, so device-side), and how
  often a second the motor's voltage and the written voltage reverse sign;
- the first fault, if any.
The frozen-encoder fault rules are out of the way unless `--frozen-rules on` (here only the hold
is measured); the breakaway probe (`limits.stuck_arm_probe`, rip_daemon/safety/breakaway_probe.py)
runs as configured either way, since it changes what the motor gets.
Each figure is reported as median, min, max and p95 over the runs; a case meets the hold goal when
the p95 of the error is at most 0.01 rad, every run's max |beta| at most 0.12 rad and no run
faults; the chatter goal when the median RMS beyond the deadband is at most twice the ideal
plant's and the median motor reversal rate at most the ideal plant's.

Rigs: the config's own (0.003 N m Coulomb, 0.65 V deadband), and rigs whose Coulomb friction and
deadband are each 30 % over or under it with stiction 1.3 or 1.5 times the Coulomb level
(`--rigs tune`); `--rigs check` draws other rigs from the same family (each factor uniform in
0.7-1.3, stiction 1.3-1.5) and other initial conditions, for a check on what was not tuned on.
Prints JSON (seeds, rigs and every run's figures included).

    python benchmarks/friction_compensation.py [--rigs tune|check] [--runs 10] [--workers 2] [--laws a,b]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import random
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Optional

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402

from hal.sim.config import AmplifierConfig, FrictionConfig  # noqa: E402
from rip_daemon.config import CompensationConfig, IntegralConfig, ShapingConfig, load_config  # noqa: E402
from rip_daemon.run.clock import VirtualClock  # noqa: E402
from rip_daemon.run.session import build_session, with_sim_driver  # noqa: E402

FRICTION_SIM = REPO / "config" / "friction-sim.yaml"
HOLD_WINDOW = (6.0, 7.0)      # s after the step: the goal's
CHATTER_WINDOW = (3.0, 8.0)   # s after the step: holding
SECONDS = 8.0
COUNTS = 2048
COUNT_RAD = 2.0 * math.pi / COUNTS
GOAL_ERROR = 0.01
GOAL_BETA = 0.12
COULOMB_NM = 0.003            # the config's own rig
DEADBAND_V = 0.65
TUNE_SEED = 20
PAPER_Q = (15.0, 1.0, 0.1, 0.1)
IDEAL = {"compensation": None, "Q": PAPER_Q, "shaping": {"kind": "none"}}  # the paper's law, raw steps
CHECK_SEED = 2020
IDEAL_FAST = dict(IDEAL, observer=(-60.0, -66.0))   # not a goal's reference: what the observer costs the hold
IDEAL_FAST_NAME = "plain LQR, observer poles -60/-66"


def config_law(base) -> CompensationConfig:
    """The shipped config's compensation."""
    return base.controller.compensation


def laws(base) -> dict[str, dict]:
    """The control laws compared: name -> run options (controller config changes)."""
    shipped = config_law(base)
    fixed = dataclasses.replace(shipped, adapt_rate=None, rest_threshold=0.0)
    out: dict[str, dict] = {
        "plain LQR": {"compensation": None},
        "integral 10 + feedforward": {"compensation": dataclasses.replace(fixed, disturbance_pole=None),
                                      "integral": 10.0},
        "feedforward alone": {"compensation": dataclasses.replace(fixed, disturbance_pole=None)},
        "feedforward + disturbance observer (the issue-10 law)": {"compensation": fixed},
        "feedforward 75 % + disturbance observer": {"compensation": dataclasses.replace(
            fixed, coulomb=0.75 * fixed.coulomb, deadband=0.75 * fixed.deadband)},
    }
    out.update(extra_laws(base))
    out["the shipped config's law (learnt, rate 3, rest threshold 0.4 V)"] = {"compensation": shipped}
    out["the shipped law without the breakaway probe (limits.stuck_arm_probe 0)"] = {
        "compensation": shipped, "limits": {"stuck_arm_probe": 0.0}}
    for wait in (0.3, 0.4):  # the probe's wait against the hold (its detection: benchmarks/frozen_encoder_rigs.py)
        out[f"the shipped law, breakaway probe after {wait:g} s"] = {"compensation": shipped,
                                                                     "limits": {"stuck_arm_probe": wait}}
    out["the shipped law started from 75 % of the config's friction and deadband"] = {
        "compensation": dataclasses.replace(shipped, coulomb=0.75 * shipped.coulomb, deadband=0.75 * shipped.deadband)}
    return out


def extra_laws(base) -> dict[str, dict]:
    """Variants tried for issue 20: learning the amplitudes, leaving a stuck arm alone, a stiffer
    hold of the arm with shaped moves."""
    fixed = dataclasses.replace(config_law(base), adapt_rate=None, rest_threshold=0.0)
    out: dict[str, dict] = {}
    for rate in (1.0, 3.0, 10.0):
        out[f"learnt, rate {rate:g}"] = {"compensation": dataclasses.replace(fixed, adapt_rate=rate)}
    out["rest threshold 0.4 V"] = {"compensation": dataclasses.replace(fixed, rest_threshold=0.4)}
    for rate, th in ((3.0, 0.2), (3.0, 0.3), (3.0, 0.6), (1.0, 0.4), (10.0, 0.4)):
        out[f"learnt, rate {rate:g}, rest threshold {th:g} V"] = {
            "compensation": dataclasses.replace(fixed, adapt_rate=rate, rest_threshold=th)}
    learnt = dataclasses.replace(fixed, adapt_rate=3.0, rest_threshold=0.4)
    out["learnt 3, rest 0.4 V, Q alpha 50"] = {"compensation": learnt, "Q": (50.0, 1.0, 0.1, 0.1)}
    out["learnt 3, rest 0.4 V, Q alpha 150, min_jerk"] = {
        "compensation": learnt, "Q": (150.0, 1.0, 0.1, 0.1), "shaping": {"kind": "min_jerk"}}
    out["learnt 3, rest 0.4 V, min_jerk"] = {"compensation": learnt, "shaping": {"kind": "min_jerk"}}
    for poles in ((-40.0, -44.0), (-60.0, -66.0), (-90.0, -99.0)):
        out[f"learnt 3, rest 0.4 V, observer poles {poles[0]:g}/{poles[1]:g}"] = {
            "compensation": learnt, "observer": poles}
    return out


def rigs(kind: str) -> list[dict]:
    """The rigs: Coulomb (N m), stiction factor, deadband (V)."""
    if kind == "tune":
        out = [{"name": "config's own rig", "coulomb": COULOMB_NM, "stiction": 1.0, "deadband": DEADBAND_V},
               {"name": "config's friction, stiction 1.5x", "coulomb": COULOMB_NM, "stiction": 1.5,
                "deadband": DEADBAND_V}]
        for fc in (0.7, 1.3):
            for fd in (0.7, 1.3):
                for st in (1.3, 1.5):
                    out.append({"name": f"Coulomb x{fc:g}, deadband x{fd:g}, stiction {st:g}x",
                                "coulomb": COULOMB_NM * fc, "stiction": st, "deadband": DEADBAND_V * fd})
        return out
    rng = random.Random(CHECK_SEED)
    out = []
    for k in range(10):
        fc, fd, st = rng.uniform(0.7, 1.3), rng.uniform(0.7, 1.3), rng.uniform(1.3, 1.5)
        out.append({"name": f"check rig {k}: Coulomb x{fc:.2f}, deadband x{fd:.2f}, stiction {st:.2f}x",
                    "coulomb": COULOMB_NM * fc, "stiction": st, "deadband": DEADBAND_V * fd})
    return out


def initial_states(seed: int, runs: int) -> list[tuple[float, float, float, float]]:
    """Seeded starts near the upright: angles within 0.02 rad, rates within 0.05 rad/s."""
    rng = random.Random(seed)
    return [(rng.uniform(-0.02, 0.02), rng.uniform(-0.02, 0.02), rng.uniform(-0.05, 0.05),
             rng.uniform(-0.05, 0.05)) for _ in range(runs)]


def reversals(values: list[float]) -> int:
    """Sign changes between successive non-zero values."""
    last, n = 0.0, 0
    for v in values:
        if v != 0.0:
            if last != 0.0 and (v > 0.0) != (last > 0.0):
                n += 1
            last = v
    return n


def run_one(args: tuple) -> dict:
    """One lockstep run: (law options, rig or None for the ideal plant, start state, seed) -> figures."""
    law, rig, x0, seed, frozen_rules = args
    base = load_config(FRICTION_SIM)
    if not frozen_rules:  # issue 20 section 5's (another part): here only the hold is measured
        base = dataclasses.replace(base, limits=dataclasses.replace(base.limits, frozen_time=100.0,
                                                                    frozen_residual=100.0))
    if "limits" in law:
        base = dataclasses.replace(base, limits=dataclasses.replace(base.limits, **law["limits"]))
    comp = law.get("compensation")
    ctl = dataclasses.replace(base.controller, compensation=comp,
                              integral=IntegralConfig(law["integral"]) if law.get("integral") else None)
    if "Q" in law:
        ctl = dataclasses.replace(ctl, lqr=dataclasses.replace(ctl.lqr, Q=list(law["Q"])))
    if "observer" in law:
        ctl = dataclasses.replace(ctl, observer=dataclasses.replace(ctl.observer, poles=list(law["observer"])))
    step = dataclasses.replace(base.reference.steps[0], at=0.0, amplitude=1.0)
    reference = dataclasses.replace(base.reference, steps=(step,))
    if "shaping" in law:
        reference = dataclasses.replace(reference, shaping=ShapingConfig(**law["shaping"]))
    config = dataclasses.replace(base, controller=ctl, reference=reference)
    config = with_sim_driver(config, initial_state=x0)
    if rig is None:
        changes = {"friction": None, "amplifier": None}
    else:
        changes = {"friction": FrictionConfig(arm_coulomb=rig["coulomb"], arm_stiction=rig["coulomb"] * rig["stiction"]),
                   "amplifier": AmplifierConfig(deadband=rig["deadband"])}
    sim = dataclasses.replace(config.driver.settings, seed=seed, encoder_counts_per_rev=COUNTS, **changes)
    config = dataclasses.replace(config, driver=dataclasses.replace(config.driver, sections={"sim": sim}))
    rows: list[tuple[float, float, float, float, float, float]] = []

    class Probe:
        def poll(self, loop) -> None:
            d = loop.driver
            truth = d.ground_truth()
            rows.append((loop.t, loop.r, truth[0], truth[1], d.output_voltage, d.applied_voltage, truth[2]))

    s = build_session(config, VirtualClock(), engage_at_once=True, services=[Probe()])
    s.run(SECONDS)
    fault = s.loop.supervisor.first_fault
    comp = getattr(s.loop.controller, "_compensate", None)  # the benchmark may reach in; the daemon may not
    learnt = None if comp is None else {"coulomb_v": round(comp.coulomb, 4), "deadband_v": round(comp.deadband, 4)}
    hold = [r for r in rows if HOLD_WINDOW[0] <= r[0] <= HOLD_WINDOW[1] + 1e-9]
    chat = [r for r in rows if CHATTER_WINDOW[0] <= r[0] <= CHATTER_WINDOW[1] + 1e-9]
    span = CHATTER_WINDOW[1] - CHATTER_WINDOW[0]
    ok = fault is None and len(hold) > 0
    return {
        "initial_state": list(x0), "seed": seed, "amplitudes_at_end": learnt,
        "fault": None if fault is None else str(fault),
        "hold_error_rad": max(abs(r[2] - r[1]) for r in hold) if ok else None,
        "max_abs_beta_rad": max(abs(r[3]) for r in rows),
        "rms_beyond_deadband_v": math.sqrt(sum(r[5] ** 2 for r in chat) / len(chat)) if ok and chat else None,
        "motor_reversals_per_s": reversals([r[5] for r in chat]) / span if ok and chat else None,
        "written_reversals_per_s": reversals([r[4] for r in chat]) / span if ok and chat else None,
        "sliding_fraction": sum(r[6] != 0.0 for r in chat) / len(chat) if ok and chat else None,
        "stuck_arm_probes_per_s": s.loop.supervisor.stuck_arm_probes / SECONDS,
    }


def spread(values: list[Optional[float]], digits: int = 4) -> Optional[dict]:
    """Median, min, max and p95 of the runs that have the figure."""
    v = [x for x in values if x is not None]
    if not v:
        return None
    a = np.asarray(v)
    return {"median": round(float(np.median(a)), digits), "min": round(float(a.min()), digits),
            "max": round(float(a.max()), digits), "p95": round(float(np.percentile(a, 95)), digits), "n": len(v)}


def summarise(runs: list[dict]) -> dict:
    """The distribution of each figure over the runs of one case, and the hold goal's verdict."""
    faults = [r["fault"] for r in runs if r["fault"]]
    err = spread([r["hold_error_rad"] for r in runs])
    beta = spread([r["max_abs_beta_rad"] for r in runs])
    out = {"runs": len(runs), "faults": len(faults), "fault_reasons": sorted(set(faults)),
           "hold_error_rad": err, "max_abs_beta_rad": beta,
           "rms_beyond_deadband_v": spread([r["rms_beyond_deadband_v"] for r in runs], 3),
           "motor_reversals_per_s": spread([r["motor_reversals_per_s"] for r in runs], 1),
           "written_reversals_per_s": spread([r["written_reversals_per_s"] for r in runs], 1),
           "sliding_fraction": spread([r["sliding_fraction"] for r in runs], 2),
           "stuck_arm_probes_per_s": spread([r["stuck_arm_probes_per_s"] for r in runs], 2)}
    out["hold_goal_met"] = bool(not faults and err is not None and err["p95"] <= GOAL_ERROR
                                and beta["max"] <= GOAL_BETA)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rigs", choices=("tune", "check"), default="tune")
    ap.add_argument("--runs", type=int, default=10, help="initial conditions per case (default 10)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--laws", default="", help="law names separated by ; (default: all)")
    ap.add_argument("--frozen-rules", choices=("on", "off"), default="off",
                    help="the frozen-encoder fault rules as configured (on) or out of the way (off, the default; "
                         "the breakaway probe runs as configured either way)")
    ap.add_argument("--rig-limit", type=int, default=0, help="only the first N rigs (development)")
    args = ap.parse_args()
    started = time.perf_counter()
    base = load_config(FRICTION_SIM)
    all_laws = laws(base)
    chosen = [n for n in all_laws if not args.laws or n in args.laws.split(";")]
    rig_list = rigs(args.rigs)[: args.rig_limit or None]
    seed0 = TUNE_SEED if args.rigs == "tune" else CHECK_SEED
    starts = initial_states(seed0, args.runs)
    seeds = [seed0 * 1000 + k for k in range(args.runs)]
    frozen = args.frozen_rules == "on"
    jobs: list[tuple[str, str, tuple]] = []
    # the ideal plant, plain LQR: the reference for the chatter goal; and with a faster observer:
    # where the quantised hold's floor comes from
    for name, law in (("plain LQR", IDEAL), (IDEAL_FAST_NAME, IDEAL_FAST)):
        for k in range(args.runs):
            jobs.append((name, "ideal plant", (law, None, starts[k], seeds[k], frozen)))
    for name in chosen:
        for rig in rig_list:
            for k in range(args.runs):
                jobs.append((name, rig["name"], (all_laws[name], rig, starts[k], seeds[k], frozen)))
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        results = list(pool.map(run_one, [j[2] for j in jobs], chunksize=2))
    grouped: dict[tuple[str, str], list[dict]] = {}
    for (law, rig, _), res in zip(jobs, results):
        grouped.setdefault((law, rig), []).append(res)
    ideal = summarise(grouped[("plain LQR", "ideal plant")])
    rms_limit = 2.0 * ideal["rms_beyond_deadband_v"]["median"]
    rev_limit = ideal["motor_reversals_per_s"]["median"]
    cases = []
    for (law, rig), runs in grouped.items():
        s = summarise(runs)
        if rig != "ideal plant":
            s["chatter_goal_met"] = bool(s["rms_beyond_deadband_v"] is not None
                                         and s["rms_beyond_deadband_v"]["median"] <= rms_limit
                                         and s["motor_reversals_per_s"]["median"] <= rev_limit)
        cases.append({"law": law, "rig": rig, **s, "per_run": runs})
    by_law = {}
    for name in chosen:
        mine = [c for c in cases if c["law"] == name and c["rig"] != "ideal plant"]
        by_law[name] = {"hold_goal_met_on": sum(c["hold_goal_met"] for c in mine),
                        "chatter_goal_met_on": sum(c["chatter_goal_met"] for c in mine), "rigs": len(mine)}
    print(json.dumps({
        "benchmark": "friction_compensation", "config": "config/friction-sim.yaml", "rigs_kind": args.rigs, "frozen_rules": args.frozen_rules,
        "encoder_counts_per_rev": COUNTS, "count_rad": COUNT_RAD, "hold_window_s": HOLD_WINDOW,
        "chatter_window_s": CHATTER_WINDOW, "goal": {"p95_hold_error_rad": GOAL_ERROR, "max_abs_beta_rad": GOAL_BETA,
                                                     "rms_beyond_deadband_v_max": rms_limit,
                                                     "motor_reversals_per_s_max": rev_limit},
        "seeds": seeds, "initial_states": [list(x) for x in starts], "rigs": rig_list,
        "laws": {n: {k: (dataclasses.asdict(v) if dataclasses.is_dataclass(v) else v) for k, v in all_laws[n].items()}
                 for n in chosen},
        "summary_by_law": by_law, "cases": cases, "wall_s": round(time.perf_counter() - started, 1)}, indent=1))


if __name__ == "__main__":
    main()
