"""Benchmark: how soon any rule could tell a frozen pendulum encoder from a working one.

A rule sees only the readings and the voltages it wrote, so it can fault a freeze only once no
working encoder could have given the same readings. For each freeze moment (the 15 of
benchmarks/frozen_encoder.py and `--random` more; the pendulum count stands still, the arm's
counts on, on the lockstep paper sim) this looks for such a legitimate run and runs it.

A legitimate run is the frozen run's own true motion until `--branch` (0.5 s) before the
freeze, and from there the same rig with a disturbance added: a voltage at the motor input, at
most `--voltage` (0.5 V), and, in a second search, a torque on the pendulum's joint too (a
draught, the encoder's cable); each held for `--hold` periods at a time (1: any shape the 200 Hz
loop can see). Its deviation from the true motion obeys the linear model sampled with the inputs held,
and every reading must stay in the frozen run's count, kept `REPLAY_MARGIN` inside it: a linear
programme (scipy.optimize.linprog, HiGHS). What it finds is then run for real: the daemon's loop
on the sim with a working encoder, the voltage played into the sim's disturbance input and the
torque as pushes; its readings and the voltages the controller wrote are compared with the frozen
run's (`replayed`). The controller sees the same readings, so it writes the same voltages, and
no rule can fault the frozen run there without faulting that working rig too.

Per moment: `voltage_only`, the legitimate run with the smallest voltage that keeps every reading
through `--window` (0.3 s) after the freeze; `voltage_and_pendulum_torque`, the smallest torque
with the voltage within its bound (then the smallest voltage at that torque); each replayed with
the frozen-encoder rules out of reach, and, where it matches, again with them armed (a fault then
would be a false trip on a working rig). `indistinguishable_until_s`: a time after the freeze
through which a voltage-only run was found that replays with everything the same, so no rule that
tolerates such a disturbance can fault the freeze by then (a lower bound: the search does not try
every tick). Beside them, when the daemon's own rules fault the freeze.

Prints one JSON object.

    python benchmarks/frozen_encoder_bound.py [--window 0.3] [--voltage 0.5] [--hold 1] [--random 45]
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
from typing import NamedTuple, Optional

import numpy as np
from scipy.linalg import expm
from scipy.optimize import linprog
from scipy.sparse import coo_matrix

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))

from frozen_encoder import FREEZE_AT, PAPER_SIM, detection, sim_with  # noqa: E402
from furuta import FurutaDynamics  # noqa: E402
from furuta.linear import linearise  # noqa: E402
from hal.sim.driver import SimDriver  # noqa: E402
from rip_daemon.config import Config, load_config  # noqa: E402
from rip_daemon.run.clock import VirtualClock  # noqa: E402
from rip_daemon.run.session import build_session, with_sim_driver  # noqa: E402

REPLAY_MARGIN = 0.02  # of a count: a candidate keeps this far inside each count, room for the
# nonlinearity the linear programme leaves out (without it the candidates fail the replay)
SEARCH_BEYOND_S = 0.2  # how far past the window `indistinguishable_until_s` is looked for


@dataclasses.dataclass
class Record:
    """One frozen run, tick by tick: readings, the voltage the motor got, the true state."""

    t: np.ndarray
    readings: np.ndarray   # (n, 2) alpha, beta as the controller saw them
    volts: np.ndarray      # (n,) the motor's voltage over [t_k, t_k+1)
    truth: np.ndarray      # (n, 4) the true state at t_k


class SampledModel(NamedTuple):
    """x[k+1] = phi x[k] + (g_volts - g_next) d[k] + g_next d[k+1] + g_torque tau[k]."""

    phi: np.ndarray
    g_volts: np.ndarray
    g_torque: np.ndarray
    g_next: np.ndarray  # the share of a voltage the sim's integrator reads at the end of the period


class Window(NamedTuple):
    """Tick indices into a Record: the branch point, the freeze, the window's last tick."""

    start: int
    freeze: int
    end: int


def window_ticks(rec: Record, at: float, branch: float, window: float) -> Window:
    t = rec.t
    return Window(int(np.searchsorted(t, at - branch - 1e-9)), int(np.searchsorted(t, at - 1e-9)),
                  int(np.searchsorted(t, at + window - 1e-9)))


def check_plain_sim(config: Config) -> None:
    """The replay swaps in its own disturbance and compares exact readings: it needs a sim with no
    disturbance, noise, delay, zero offset, friction, amplifier, pushes or faults of its own."""
    sim = config.driver.settings
    extras = {"disturbance": sim.disturbance, "noise_std": sim.noise_std, "delay_ticks": sim.delay_ticks,
              "pendulum_offset": sim.pendulum_offset, "friction": sim.friction, "amplifier": sim.amplifier,
              "pushes": sim.pushes, "faults": sim.faults}
    present = [k for k, v in extras.items() if v]
    if present:
        raise SystemExit(f"frozen_encoder_bound: the sim must be plain; this one sets {', '.join(present)}")


def out_of_reach(config: Config) -> Config:
    """The config with the frozen-encoder rules unable to fire: the frozen run goes on past its
    detection, and a replay shows what the rig did, not what a fault made of it."""
    return dataclasses.replace(config, limits=dataclasses.replace(
        config.limits, frozen_residual=1e9, frozen_time=1e9))


def daemon_faults(config: Config, rec: Record, run: dict, start: int, end: int) -> Optional[str]:
    """The first fault the daemon's own rules raise on the legitimate run by tick `end`, if any (a
    false trip on a working rig)."""
    return replay(config, rec, run, start, end, rules=True)["fault"]


def record(config: Config, at: float, until: float) -> Record:
    """The frozen run with the frozen-encoder rules out of reach, so it goes on past detection."""
    from hal.sim.config import FaultConfig

    rows: list[tuple] = []

    class Probe:
        def poll(self, loop) -> None:
            drv = loop.driver
            rows.append((loop.t, loop.alpha, loop.beta, drv.applied_voltage, *drv.ground_truth()))

    cfg = sim_with(out_of_reach(config), faults=(FaultConfig(at=at, kind="frozen_pendulum_encoder"),))
    build_session(cfg, VirtualClock(), engage_at_once=True, services=[Probe()]).run(until)
    a = np.array(rows, dtype=float)
    return Record(t=a[:, 0], readings=a[:, 1:3], volts=a[:, 3], truth=a[:, 4:8])


def sampled_model(plant, period: float, substeps: int) -> SampledModel:
    """The linear model at upright sampled with the inputs held over each period. The sim's last
    RK4 stage of a period reads the voltage at the period's end, h/6 B with h one substep: that
    share comes from the next period's disturbance (g_next)."""
    a, b = linearise(plant)
    dyn, x0 = FurutaDynamics(plant), (0.0, 0.0, 0.0, 0.0)
    b_torque = np.array(dyn.derivative(x0, 0.0, False, 1.0)) - np.array(dyn.derivative(x0, 0.0))
    m = np.zeros((6, 6))
    m[:4, :4], m[:4, 4], m[:4, 5] = a, b[:, 0], b_torque  # exact: the derivative is affine in the torque
    e = expm(m * period)
    return SampledModel(e[:4, :4], e[:4, 4], e[:4, 5], b[:, 0] * period / substeps / 6.0)


def legitimate_run(rec: Record, start: int, end: int, model: SampledModel, quantum: float,
                   voltage: float, torque_allowed: bool, margin: float = REPLAY_MARGIN,
                   hold: int = 1) -> Optional[dict]:
    """A working encoder that gives every reading until tick `end`: the run's own true motion at
    tick `start`, disturbed from there. Without a torque, the smallest voltage (within `voltage`)
    that makes one; with one, the smallest torque with the voltage within `voltage`, then the
    smallest voltage at that torque. None when there is none. `margin` (of a count) shrinks every
    count; the voltage and the torque change only every `hold` periods.

    Variables: the state's deviation from the truth at each tick (4 n), the voltage over each
    period (n: the last one reaches tick `end` through g_next), the torque over each period
    (n - 1), then the voltage bound w and the torque bound s."""
    n = end - start + 1
    nx = 4 * n
    volt, torq = nx, nx + n              # first voltage, first torque variable
    w_var, s_var = nx + 2 * n - 1, nx + 2 * n
    n_var = s_var + 1
    eq_rows: list[int] = []
    eq_cols: list[int] = []
    eq_vals: list[float] = []

    def put(row: int, col: int, value: float) -> None:
        eq_rows.append(row)
        eq_cols.append(col)
        eq_vals.append(value)

    eq = 0
    for k in range(n - 1):
        for i in range(4):
            put(eq, 4 * (k + 1) + i, 1.0)
            for j in range(4):
                if model.phi[i, j] != 0.0:
                    put(eq, 4 * k + j, -model.phi[i, j])
            put(eq, volt + k, model.g_next[i] - model.g_volts[i])
            put(eq, volt + k + 1, -model.g_next[i])
            put(eq, torq + k, -model.g_torque[i])
            eq += 1
    # each disturbance held `hold` periods at a time: the torque from the branch, the voltage from the
    # period after it (the first period's voltage is pinned to 0 below)
    for first, count, block_start in ((volt, n, 1), (torq, n - 1, 0)):
        for k in range(block_start + 1, count):
            if (k - block_start) % hold:
                put(eq, first + k, 1.0)
                put(eq, first + k - 1, -1.0)
                eq += 1
    a_eq = coo_matrix((eq_vals, (eq_rows, eq_cols)), shape=(eq, n_var)).tocsr()
    ub_rows: list[int] = []
    ub_cols: list[int] = []
    ub_vals: list[float] = []
    r = 0
    for first, count, bound in ((volt, n, w_var), (torq, n - 1, s_var)):  # |d| <= w, |tau| <= s
        for k in range(count):
            for sign in (1.0, -1.0):
                ub_rows += [r, r]
                ub_cols += [first + k, bound]
                ub_vals += [sign, -1.0]
                r += 1
    a_ub = coo_matrix((ub_vals, (ub_rows, ub_cols)), shape=(r, n_var)).tocsr()
    half = quantum * (0.5 - margin)
    bounds: list[tuple] = [(0.0, 0.0)] * 4  # the run itself at `start`: the same history, the same readings
    for k in range(start + 1, end + 1):      # then each reading stays in its count; the rates are free
        for axis in (0, 1):
            centre = rec.readings[k, axis] - rec.truth[k, axis]
            bounds.append((centre - half, centre + half))
        bounds += [(None, None), (None, None)]
    # no voltage in the first period: the integrator already reads it at the end of the one before
    bounds += [(0.0, 0.0)] + [(None, None)] * (n - 1) + [(None, None)] * (n - 1)
    bounds += [(0.0, voltage), (0.0, None if torque_allowed else 0.0)]
    cost = np.zeros(n_var)
    cost[s_var if torque_allowed else w_var] = 1.0
    def solve(c: np.ndarray, b: list) -> Optional[object]:
        return solved(lambda method: linprog(c, A_ub=a_ub, b_ub=np.zeros(r), A_eq=a_eq, b_eq=np.zeros(eq),
                                             bounds=b, method=method,
                                             options={"primal_feasibility_tolerance": 1e-10}))
    res = solve(cost, bounds)
    if res is None:
        return None
    torque = float(res.x[s_var])
    if torque_allowed:  # at that torque, the smallest voltage (else any up to the bound is as good)
        bounds[s_var] = (0.0, torque * (1.0 + 1e-9) + 1e-15)
        cost[s_var], cost[w_var] = 0.0, 1.0
        res = solve(cost, bounds) or res
    volts = res.x[volt:volt + n]
    return {"voltage_V": float(np.max(np.abs(volts))), "torque_Nm": torque, "volts": volts,
            "torque": res.x[torq:torq + n - 1]}


UNSOLVED: list[str] = []  # programmes no method could settle (each counted as "no run found")


def solved(attempt) -> Optional[object]:
    """The optimum, or None when the programme is infeasible (no such run). When HiGHS can settle
    neither way (numerical trouble near the edge of feasibility), its other methods are tried; a
    programme none settles counts as no run found, which can only make every figure here more
    cautious, and is listed in the output."""
    for method in ("highs", "highs-ipm", "highs-ds"):
        res = attempt(method)
        if res.status == 0:
            return res
        if res.status == 2:
            return None
    UNSOLVED.append(res.message)
    return None


def replay(config: Config, rec: Record, run: dict, start: int, end: int, rules: bool = False) -> dict:
    """The legitimate run itself: the daemon's loop on the sim with a working encoder, the
    candidate's voltage added at the motor input and its torque pushed on the pendulum. How many of
    its readings, and of the voltages the controller wrote, from tick `start` to `end` differ from
    the frozen run's; with `rules`, the frozen-encoder rules armed as configured, and any fault."""
    from hal.sim.config import PushConfig

    period, t0 = config.period_s, rec.t[start]
    volts = run["volts"]

    def disturbance(t: float) -> float:  # plant time -> the candidate's voltage over that period
        k = math.floor((t - t0) / period + 1e-9)
        return float(volts[k]) if 0 <= k < len(volts) else 0.0

    half_substep = 0.5 * period / config.driver.settings.substeps  # the sim reads a push at each
    pushes = tuple(PushConfig(at=t0 + k * period - half_substep, torque=float(tau), duration=period)
                   for k, tau in enumerate(run["torque"]) if tau != 0.0)  # substep's start: no edge there
    seen: list[tuple[float, float, float]] = []

    class Probe:
        def poll(self, loop) -> None:
            seen.append((loop.alpha, loop.beta, loop.driver.applied_voltage))

    session = build_session(sim_with(config if rules else out_of_reach(config), pushes=pushes), VirtualClock(),
                            engage_at_once=True, services=[Probe()])
    driver = session.loop.driver
    if not isinstance(driver, SimDriver) or not hasattr(driver, "_disturbance"):
        raise SystemExit("frozen_encoder_bound: the sim driver no longer takes a disturbance source")
    driver._disturbance = disturbance  # the sim's input-disturbance source, played back
    session.run(rec.t[end] + 0.5 * period)
    got = np.array(seen[start:end + 1])
    out = {"readings_that_differ": int(np.sum(np.any(got[:, :2] != rec.readings[start:end + 1], axis=1))),
           "voltages_that_differ": int(np.sum(got[:, 2] != rec.volts[start:end + 1]))}
    if rules:
        first = session.loop.supervisor.first
        out["fault"] = first.reason if first is not None else None
    return out


def replays_exactly(replayed: dict) -> bool:
    return replayed["readings_that_differ"] == 0 and replayed["voltages_that_differ"] == 0


def indistinguishable_until(config: Config, rec: Record, ticks: Window, model: SampledModel, quantum: float,
                            voltage: float, hold: int) -> Optional[float]:
    """s after the freeze through which a voltage-only legitimate run was found that replays with
    everything the same (None: none found, not even at the freeze tick). A lower bound on how long
    the freeze stays indistinguishable: the linear programme's last feasible tick, by bisection (a
    longer window only adds constraints), replayed; if that replay fails, a tick below it whose
    replay holds, by bisection again (whether a replay holds is not monotone, so a later tick may
    also hold: the search does not try them all)."""
    found: dict[int, Optional[dict]] = {}

    def candidate(k: int) -> Optional[dict]:  # inside the margin if it can, else to the counts' edges
        if k not in found:
            found[k] = (legitimate_run(rec, ticks.start, k, model, quantum, voltage, False, hold=hold)
                        or legitimate_run(rec, ticks.start, k, model, quantum, voltage, False, margin=0.0,
                                          hold=hold))
        return found[k]

    def last(ok, top: int) -> Optional[int]:  # the last tick in [freeze, top] with ok(tick), by bisection
        lo, hi = ticks.freeze - 1, top + 1
        while hi - lo > 1:
            mid = (lo + hi) // 2
            lo, hi = (mid, hi) if ok(mid) else (lo, mid)
        return lo if lo >= ticks.freeze else None  # lo only ever moves to a tick where ok held

    def holds(k: int) -> bool:
        run = candidate(k)
        return run is not None and replays_exactly(replay(config, rec, run, ticks.start, k))

    k = last(lambda j: candidate(j) is not None, ticks.end)
    if k is not None and not holds(k):
        k = last(holds, k - 1)
    return None if k is None else round(float(rec.t[k] - rec.t[ticks.freeze]), 4)


def gravity_per_count(plant, quantum: float) -> float:
    """N m: gravity's torque on the pendulum one count from upright, the scale for a torque."""
    return plant.pendulum_mass * plant.gravity * plant.pendulum_length / 2.0 * math.sin(quantum)


def case(config: Config, at: float, window: float, branch: float, voltage: float, hold: int,
         model: SampledModel, quantum: float) -> dict:
    """One freeze moment: the legitimate runs through the window, replayed; how long the freeze
    stays indistinguishable; and when the daemon's own rules fault it."""
    plant = config.driver.settings.plant
    rec = record(config, at, at + window + SEARCH_BEYOND_S + 0.05)
    ticks = window_ticks(rec, at, branch, window)
    out: dict = {"at": at}
    for name, torque_allowed in (("voltage_only", False), ("voltage_and_pendulum_torque", True)):
        run = legitimate_run(rec, ticks.start, ticks.end, model, quantum, voltage, torque_allowed, hold=hold)
        if run is None:
            out[name] = None
            continue
        replayed = replay(config, rec, run, ticks.start, ticks.end)
        out[name] = {
            "voltage_max_abs_V": run["voltage_V"],
            "pendulum_torque_max_abs_Nm": run["torque_Nm"],
            "torque_over_one_count_of_gravity": run["torque_Nm"] / gravity_per_count(plant, quantum),
            "replayed": replayed,
            "readings_compared": ticks.end - ticks.start + 1,
            "of_them_after_the_freeze": ticks.end - ticks.freeze,
            # the working rig under the daemon's own rules: a fault here would be a false trip
            "daemon_fault_on_the_working_rig": (daemon_faults(config, rec, run, ticks.start, ticks.end)
                                                if replays_exactly(replayed) else None),
        }
    beyond = window_ticks(rec, at, branch, window + SEARCH_BEYOND_S)
    out["indistinguishable_until_s"] = indistinguishable_until(config, rec, beyond, model, quantum, voltage, hold)
    out["detected_after_s"] = detection(config, at, "frozen_pendulum_encoder")["detected_after_s"]
    return out


def summary(cases: list, window: float) -> dict:
    """How many freezes the daemon caught within the window, and how many no rule could have
    without faulting a working encoder under the disturbance."""
    def proved(c: dict, name: str) -> bool:
        return c[name] is not None and replays_exactly(c[name]["replayed"])

    caught = [c for c in cases if c["detected_after_s"] is not None]
    bounded = [c for c in caught if c["indistinguishable_until_s"] is not None]
    return {
        "cases": len(cases),
        "detected_within_window": sum(1 for c in caught if c["detected_after_s"] <= window + 1e-9),
        "detected_after_s_max": max((c["detected_after_s"] for c in caught), default=None),
        "indistinguishable_through_window_voltage_only": [c["at"] for c in cases if proved(c, "voltage_only")],
        "indistinguishable_through_window_with_a_pendulum_torque": [
            {"at": c["at"], "torque_Nm": c["voltage_and_pendulum_torque"]["pendulum_torque_max_abs_Nm"],
             "voltage_V": c["voltage_and_pendulum_torque"]["voltage_max_abs_V"]}
            for c in cases if not proved(c, "voltage_only") and proved(c, "voltage_and_pendulum_torque")],
        "daemon_faults_on_the_working_rigs": [
            {"at": c["at"], "search": name, "fault": c[name]["daemon_fault_on_the_working_rig"]}
            for c in cases for name in ("voltage_only", "voltage_and_pendulum_torque")
            if c[name] is not None and c[name]["daemon_fault_on_the_working_rig"] is not None],
        "detection_after_indistinguishable_s_median": float(np.median(
            [c["detected_after_s"] - c["indistinguishable_until_s"] for c in bounded])) if bounded else None,
        "detection_after_indistinguishable_s_max": max(
            (c["detected_after_s"] - c["indistinguishable_until_s"] for c in bounded), default=None),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--window", type=float, default=0.3, help="s after the freeze the readings are compared")
    ap.add_argument("--voltage", type=float, default=0.5, help="V: the largest voltage disturbance allowed")
    ap.add_argument("--hold", type=int, default=1, help="periods each disturbance is held at a time")
    ap.add_argument("--branch", type=float, default=0.5,
                    help="s before the freeze the legitimate run may begin to differ from the frozen one")
    ap.add_argument("--random", type=int, default=45, help="freeze moments drawn at random besides the fixed 15")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--at", type=float, action="append", help="only this freeze moment (s); again for more")
    args = ap.parse_args()
    if args.hold < 1:
        raise SystemExit("frozen_encoder_bound: --hold must be at least 1")

    started = time.perf_counter()
    config = with_sim_driver(load_config(PAPER_SIM))
    check_plain_sim(config)
    sim = config.driver.settings
    quantum = 2.0 * math.pi / sim.encoder_counts_per_rev
    model = sampled_model(sim.plant, config.period_s, sim.substeps)
    draw = random.Random(args.seed)
    moments = args.at or list(FREEZE_AT) + sorted(round(draw.uniform(0.5, 39.5), 3) for _ in range(args.random))
    cases = [case(config, at, args.window, args.branch, args.voltage, args.hold, model, quantum) for at in moments]
    print(json.dumps({
        "benchmark": "frozen_encoder_bound",
        "window_s": args.window,
        "voltage_disturbance_max_V": args.voltage,
        "voltage_held_periods": args.hold,
        "branch_s": args.branch,
        "replay_margin_counts": REPLAY_MARGIN,
        "one_count_of_gravity_Nm": gravity_per_count(sim.plant, quantum),
        "cases": cases,
        "summary": summary(cases, args.window),
        "programmes_unsettled": len(UNSOLVED),
        "wall_s": round(time.perf_counter() - started, 1),
    }, indent=2))


if __name__ == "__main__":
    main()
