"""Benchmark: `rip-daemon commission` on rigs nobody tuned for, against the paper's config.

Each rig (seeded) is 10-20 % off Table 1 in every plant parameter but gravity (a random sign
each), its pendulum damping 5e-5 to 1e-4, with arm Coulomb friction and a deadband within
+/-30 % of 0.003 N m and 0.65 V, stiction 1.2-1.5x Coulomb, an amplifier of gain 0.9 and an
offset within +/-0.05 V, and readings one tick late. The input config knows only Table 1 (the
paper's gains and the shipped swing-up). `commission --no-verify` runs as a user would run it
(a subprocess, lockstep sim); then both configs run on the same rig, measured at the device (the
sim's true state):
- hold: from near upright, a 1 rad step at 1 s; the largest |alpha - r| 6-7 s after the step
  (over HOLD_STARTS initial conditions: median and max), max |beta| from 2 s on, balanced or not;
- swing-up: from hanging (SWING_STARTS initial conditions): the catch time, and balanced at 12 s.
Goals (issue): the commissioned config holds within 0.015 rad, swings up within 5 s and catches.
Rig time is the plant time the command's experiments use (what a real rig would spend).

    python benchmarks/commission.py [--rigs 10] [--seed 2026] [--samples 50]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from hal.sim.config import AmplifierConfig, FrictionConfig  # noqa: E402
from rip_daemon.config import Config, load_config, parse_config  # noqa: E402
from rip_daemon.control.reference import Step  # noqa: E402
from rip_daemon.robustness.sampling import VARIED  # noqa: E402
from rip_daemon.run.clock import VirtualClock  # noqa: E402
from rip_daemon.run.session import build_session, with_sim_driver  # noqa: E402
from rip_daemon.safety.faults import State  # noqa: E402

BASE = REPO / "config" / "show-sim.yaml"
HOLD_STARTS, SWING_STARTS = 5, 3
STEP_AT, STEP_RAD = 1.0, 1.0
HOLD_GOAL_RAD, SWING_GOAL_S = 0.015, 5.0


def draw_rig(seed: int, index: int, table1: Any) -> dict[str, Any]:
    rng = np.random.default_rng([seed, index])
    plant = {k: getattr(table1, k) * (1 + rng.choice([-1, 1]) * rng.uniform(0.10, 0.20)) for k in VARIED}
    plant["pendulum_damping"] = float(rng.uniform(5e-5, 1e-4))
    plant["gravity"] = table1.gravity
    coulomb = 0.003 * float(rng.uniform(0.7, 1.3))
    return {"plant": {k: float(v) for k, v in plant.items()}, "arm_coulomb": coulomb,
            "arm_stiction": coulomb * float(rng.uniform(1.2, 1.5)), "deadband": 0.65 * float(rng.uniform(0.7, 1.3)),
            "gain": 0.9, "offset": float(rng.uniform(-0.05, 0.05)), "delay_ticks": 1}


def input_config_text(rig: dict[str, Any]) -> str:
    """The show config (Table 1, the paper's gains, the shipped swing-up) on this rig, lockstep."""
    data = yaml.safe_load(BASE.read_text())
    data["controller"].pop("compensation", None)
    data["controller"].pop("integral", None)
    data["reference"] = {"steps": []}
    data["telemetry"] = {"path": None}
    data.pop("control", None)
    data["driver"] = {"kind": "sim", "sim": {
        "realtime": False, "plant": rig["plant"], "delay_ticks": rig["delay_ticks"],
        "friction": {"arm_coulomb": rig["arm_coulomb"], "arm_stiction": rig["arm_stiction"]},
        "amplifier": {"deadband": rig["deadband"], "gain": rig["gain"], "offset": rig["offset"]}}}
    return yaml.safe_dump(data, sort_keys=False)


def run(config: Config, seconds: float, steps: tuple[Step, ...], initial: tuple[float, float, float, float],
        engage_at_once: bool) -> dict[str, Any]:
    config = with_sim_driver(config, initial_state=initial)
    config = dataclasses.replace(config, reference=dataclasses.replace(config.reference, steps=steps))
    rows: list[tuple[float, float, float, float, bool]] = []

    class Probe:
        def poll(self, loop: Any) -> None:
            x = loop.driver.ground_truth()
            rows.append((loop.t, x[0], math.remainder(x[1], 2 * math.pi), loop.r,
                         loop.supervisor.state is State.BALANCING))

    session = build_session(config, VirtualClock(), engage_at_once=engage_at_once, services=[Probe()])
    session.run(seconds)
    sup = session.loop.supervisor
    return {"rows": rows, "catch_s": sup.first_catch_t, "fault": sup.first_fault, "engaged_at": sup.engaged_at}


def hold(config: Config, rng: np.random.Generator) -> dict[str, Any]:
    no_swing = dataclasses.replace(config, controller=dataclasses.replace(config.controller, swing_up=None))
    errors, betas, balanced = [], [], 0
    for _ in range(HOLD_STARTS):
        beta0 = float(rng.uniform(-0.03, 0.03))
        r = run(no_swing, STEP_AT + 7.5, (Step(at=STEP_AT, amplitude=STEP_RAD),), (0.0, beta0, 0.0, 0.0), True)
        window = [abs(a - ref) for t, a, b, ref, ok in r["rows"] if STEP_AT + 6 <= t < STEP_AT + 7]
        ok = all(row[4] for row in r["rows"]) and r["fault"] is None
        balanced += ok
        errors.append(max(window) if window and ok else math.inf)
        betas.append(max(abs(row[2]) for row in r["rows"] if row[0] >= 2.0))
    return {"hold_error_rad": errors, "max_abs_beta_rad": betas, "balanced": balanced, "hold_starts": HOLD_STARTS}


def swing(config: Config, rng: np.random.Generator) -> dict[str, Any]:
    times, balanced = [], 0
    for _ in range(SWING_STARTS):
        hanging = math.pi + float(rng.uniform(-0.1, 0.1))
        r = run(config, 12.0, (), (0.0, hanging, 0.0, 0.0), True)
        ok = bool(r["rows"] and r["rows"][-1][4]) and r["fault"] is None
        balanced += ok
        times.append(r["catch_s"] if r["catch_s"] is not None else math.inf)
    return {"swing_up_s": times, "balanced_at_12_s": balanced, "swing_starts": SWING_STARTS}


def commission(config_text: str, samples: int, folder: Path) -> tuple[dict[str, Any], str, float]:
    (folder / "rig.yaml").write_text(config_text)
    started = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "rip_daemon", "commission", "--config", str(folder / "rig.yaml"),
                           "-o", str(folder / "tuned.yaml"), "--no-verify", "--json", "--samples", str(samples)],
                          capture_output=True, text=True, cwd=REPO)
    wall = time.perf_counter() - started
    if done.returncode != 0:
        refused: dict[str, Any] = {"exit": done.returncode, "error": done.stderr.strip().splitlines()[-1:]}
        try:   # exit 5 still prints --json: what identify found and what the check gave
            said = json.loads(done.stdout)
            refused["identified"] = identified_figures(said.get("identified"))
            refused["check_attempts"] = (said.get("check") or {}).get("attempts")
        except (ValueError, KeyError, TypeError):   # no JSON, or not the shape expected: the error line stands
            pass
        return refused, "", wall
    return json.loads(done.stdout), (folder / "tuned.yaml").read_text(), wall


def identified_figures(identified: Any) -> Any:
    """What says how identify went: its residuals, its judgement and the starts it ran from."""
    if not identified:
        return None
    return {"residual_rms": identified["residual_rms"], "model_fits": identified["model_fits"]["value"],
            "starts": identified.get("starts")}


def finite(value: Any) -> Any:
    """The JSON's numbers: an infinite one (never caught, fell) becomes null."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [finite(v) for v in value]
    return value


def summary(values: list[float]) -> dict[str, float]:
    arr = np.asarray(values, dtype=float)
    return {"median": float(np.median(arr)), "min": float(arr.min()), "max": float(arr.max())}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rigs", type=int, default=10)
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--samples", type=int, default=50, help="the check's samples per rig (the command's default: 200)")
    args = ap.parse_args()
    table1 = load_config(BASE).plant
    out = []
    for i in range(args.rigs):
        rig = draw_rig(args.seed, i, table1)
        text = input_config_text(rig)
        with tempfile.TemporaryDirectory() as tmp:
            result, tuned_text, wall = commission(text, args.samples, Path(tmp))
        entry: dict[str, Any] = {"index": i, "rig": rig, "commission_wall_s": round(wall, 1)}
        paper = parse_config(text)
        rng = np.random.default_rng([args.seed, i, 1])
        entry["paper"] = {**hold(paper, rng), **swing(paper, rng)}
        if tuned_text:
            tuned = parse_config(tuned_text)
            rng = np.random.default_rng([args.seed, i, 1])   # the same starts
            entry["commissioned"] = {**hold(tuned, rng), **swing(tuned, rng)}
            entry["check_fraction"] = result["check"]["fraction"]
            entry["retuned"] = result["check"]["retuned"]
            entry["rig_time_s"] = result["rig_time_s"]
            entry["identified"] = identified_figures(result.get("identified"))
        else:
            entry["commissioned"] = None
            entry["commission_error"] = result
        out.append(entry)
        print(json.dumps({"rig": i, "done": True}), file=sys.stderr, flush=True)

    def side(key: str) -> dict[str, Any]:
        rows = [e[key] for e in out if e[key] is not None]
        holds = [max(r["hold_error_rad"]) for r in rows]        # inf: a start fell or faulted
        swings = [max(r["swing_up_s"]) for r in rows]           # inf: a start was never caught
        held = [h for h in holds if math.isfinite(h)]
        caught = [s for s in swings if math.isfinite(s)]
        return {"rigs": len(rows),
                "rigs_with_a_start_that_fell": len(holds) - len(held),
                "rigs_with_a_start_never_caught": len(swings) - len(caught),
                # over the rigs where every start balanced (caught): the worst start of each
                "worst_hold_error_rad": summary(held) if held else None,
                "worst_max_abs_beta_rad": summary([max(r["max_abs_beta_rad"]) for r in rows]) if rows else None,
                "slowest_swing_up_s": summary(caught) if caught else None,
                "rigs_holding_within_goal": sum(h <= HOLD_GOAL_RAD for h in holds),
                "rigs_swinging_up_within_goal": sum(s <= SWING_GOAL_S for s in swings),
                "balanced_fraction": (sum(r["balanced"] + r["balanced_at_12_s"] for r in rows)
                                      / sum(r["hold_starts"] + r["swing_starts"] for r in rows)) if rows else None}

    print(json.dumps(finite({"benchmark": "commission", "seed": args.seed, "rigs": args.rigs, "samples": args.samples,
                             "paper": side("paper"), "commissioned": side("commissioned"),
                             "rig_time_s": summary([e["rig_time_s"] for e in out if "rig_time_s" in e])
                             if any("rig_time_s" in e for e in out) else None,
                             "per_rig": out}), indent=1))


if __name__ == "__main__":
    main()
