"""Benchmark: how soon any rule could tell a frozen pendulum encoder from a working one.

For each freeze moment (the 15 of benchmarks/frozen_encoder.py and `--random` more; the pendulum
count stands still, the arm's counts on, on the lockstep paper sim) this asks the readings
themselves: is there a legitimate run, a working encoder on the same rig, that gives every
reading of the frozen run, bit for bit, until `--window` (0.3 s) after the freeze? The
controller sees the same readings, so it writes the same voltages; no rule that sees only the
readings and the voltages can fault the frozen run within the window without faulting that
working rig too.

A legitimate run is the frozen run's own true motion until `--branch` (0.5 s) before the freeze,
and from there the same with a disturbance added: a voltage at the motor input, at most
`--voltage` (the 1-hour soak's 0.5 V) and of any shape, and, in the second search, a torque on the
pendulum's joint (a draught, the encoder's cable). Its deviation from the true motion obeys the
linear model sampled with the inputs held, and every reading must stay in its count: a linear
programme (scipy.optimize.linprog, HiGHS). `voltage_only` is the smallest voltage that makes
one exist, `voltage_and_pendulum_torque` the smallest torque with the voltage within its bound.
Each one found is then run for real: the daemon's loop on the sim with a working encoder, the
voltage played into the sim's disturbance input and the torque as pushes, its readings compared
with the frozen run's count for count (`replayed`). `legitimate_run_ruled_out_after_s` is the
first tick at which no voltage-only run exists: no rule that tolerates such a disturbance can
fault sooner (a run branching earlier could only add candidates), and only a rule with the model
exact and no margin could fault that soon. Beside them, when the daemon's rules fault the freeze.

Prints one JSON object.

    python benchmarks/frozen_encoder_bound.py [--window 0.3] [--voltage 0.5] [--random 45]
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
from scipy.linalg import expm
from scipy.optimize import linprog
from scipy.sparse import coo_matrix

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))

from frozen_encoder import FREEZE_AT, PAPER_SIM, detection, sim_with  # noqa: E402
from furuta import FurutaDynamics  # noqa: E402
from furuta.linear import linearise  # noqa: E402
from rip_daemon.config import load_config  # noqa: E402
from rip_daemon.run.clock import VirtualClock  # noqa: E402
from rip_daemon.run.session import build_session  # noqa: E402

REPLAY_MARGIN = 0.02  # of a count: a candidate to replay keeps this far inside each count if it can,
# room for the nonlinearity the linear programme leaves out


@dataclasses.dataclass
class Record:
    """One frozen run, tick by tick: readings, the voltage the motor got, the true state."""

    t: np.ndarray
    readings: np.ndarray   # (n, 2) alpha, beta as the controller saw them
    volts: np.ndarray      # (n,) the motor's voltage over [t_k, t_k+1)
    truth: np.ndarray      # (n, 4) the true state at t_k


def record(config, at: float, until: float) -> Record:
    """The frozen run with the frozen-encoder rules out of reach, so it goes on past detection."""
    from hal.sim.config import FaultConfig

    lax = dataclasses.replace(config, limits=dataclasses.replace(
        config.limits, frozen_residual=1e9, frozen_time=1e9))
    rows: list[tuple] = []

    class Probe:
        def poll(self, loop) -> None:
            drv = loop.driver
            rows.append((loop.t, loop.alpha, loop.beta, drv.applied_voltage, *drv.ground_truth()))

    cfg = sim_with(lax, faults=(FaultConfig(at=at, kind="frozen_pendulum_encoder"),))
    build_session(cfg, VirtualClock(), engage_at_once=True, services=[Probe()]).run(until)
    a = np.array(rows, dtype=float)
    return Record(t=a[:, 0], readings=a[:, 1:3], volts=a[:, 3], truth=a[:, 4:8])


def sampled_model(plant, period: float, substeps: int) -> tuple[np.ndarray, ...]:
    """Phi, Gamma_voltage, Gamma_torque: the linear model at upright sampled with the inputs held;
    and Gamma_next, the share of a voltage disturbance the sim's integrator takes from the next
    period (the last RK4 stage of a period reads the input at its end: h/6 B, h one substep)."""
    a, b = linearise(plant)
    dyn, x0 = FurutaDynamics(plant), (0.0, 0.0, 0.0, 0.0)
    b_torque = np.array(dyn.derivative(x0, 0.0, False, 1.0)) - np.array(dyn.derivative(x0, 0.0))
    m = np.zeros((6, 6))
    m[:4, :4], m[:4, 4], m[:4, 5] = a, b[:, 0], b_torque  # exact: the derivative is affine in the torque
    e = expm(m * period)
    return e[:4, :4], e[:4, 4], e[:4, 5], b[:, 0] * period / substeps / 6.0


def legitimate_run(rec: Record, start: int, end: int, model, quantum: float, voltage: float,
                   torque_allowed: bool, margin: float = 0.0) -> dict | None:
    """A working encoder that gives every reading until tick `end`, the run's own true motion up
    to tick `start` and disturbed from there: the smallest
    voltage disturbance (torque_allowed False) or, with the voltage within `voltage`, the smallest
    pendulum torque that makes one; None when there is none. Variables, each tick: the state's
    deviation from the truth (4), the voltage and torque causing it (2); then the two bounds.
    `margin` (of a count) shrinks every count's interval."""
    phi, g_v, g_t, g_next = model
    n = end - start + 1              # states 0..n-1 of the window, inputs 0..n-2
    nx, nu = 4 * n, 2 * (n - 1)
    n_var = nx + nu + 2              # ..., voltage bound w, torque bound s
    w_var, s_var = n_var - 2, n_var - 1
    rows, cols, vals = [], [], []
    eq = 0
    for k in range(n - 1):  # x[k+1] - Phi x[k] - (g_v - g_next) d[k] - g_next d[k+1] - g_t tau[k] = 0
        for i in range(4):
            rows.append(eq); cols.append(4 * (k + 1) + i); vals.append(1.0)
            for j in range(4):
                if phi[i, j] != 0.0:
                    rows.append(eq); cols.append(4 * k + j); vals.append(-phi[i, j])
            rows += [eq, eq]; cols += [nx + 2 * k, nx + 2 * k + 1]; vals += [g_next[i] - g_v[i], -g_t[i]]
            if k + 1 < n - 1:        # past the window the voltage disturbance is 0
                rows.append(eq); cols.append(nx + 2 * (k + 1)); vals.append(-g_next[i])
            eq += 1
    a_eq = coo_matrix((vals, (rows, cols)), shape=(eq, n_var)).tocsr()
    ub_rows, ub_cols, ub_vals = [], [], []
    r = 0
    for k in range(n - 1):           # |d[k]| <= w, |tau[k]| <= s
        for offset, bound in ((0, w_var), (1, s_var)):
            for sign in (1.0, -1.0):
                ub_rows += [r, r]; ub_cols += [nx + 2 * k + offset, bound]; ub_vals += [sign, -1.0]
                r += 1
    a_ub = coo_matrix((ub_vals, (ub_rows, ub_cols)), shape=(r, n_var)).tocsr()
    half = quantum * (0.5 - margin)
    bounds: list[tuple] = []
    bounds += [(0.0, 0.0)] * 4       # the run itself at `start`: the same history, the same readings
    for k in range(start + 1, end + 1):  # then each reading stays in its count; the rates are free
        for axis in (0, 1):
            centre = rec.readings[k, axis] - rec.truth[k, axis]
            bounds.append((centre - half, centre + half))
        bounds += [(None, None), (None, None)]
    bounds += [(0.0, 0.0), (None, None)] + [(None, None)] * (nu - 2)  # none in the first period: the
    # integrator reads the window's first input already at the end of the period before it
    bounds += [(0.0, voltage if torque_allowed else None), (0.0, None if torque_allowed else 0.0)]
    cost = np.zeros(n_var)
    cost[s_var if torque_allowed else w_var] = 1.0
    res = linprog(cost, A_ub=a_ub, b_ub=np.zeros(r), A_eq=a_eq, b_eq=np.zeros(eq), bounds=bounds,
                  method="highs", options={"primal_feasibility_tolerance": 1e-10})
    if res.status != 0:
        return None
    x = res.x
    return {"voltage_V": float(x[w_var]), "torque_Nm": float(x[s_var]), "deviation0": x[:4],
            "volts": x[nx:nx + nu:2], "torque": x[nx + 1:nx + nu:2]}


def replay(config, rec: Record, run: dict, start: int, end: int) -> dict:
    """The legitimate run itself: the daemon's loop on the sim with a working encoder, the
    candidate's voltage added at the motor input and its torque pushed on the pendulum. How many of
    its readings from tick `start` to `end` differ from the frozen run's, and any fault by then."""
    from hal.sim.config import PushConfig

    period, t0 = config.period_s, rec.t[start]
    volts = run["volts"]

    def disturbance(t: float) -> float:  # plant time -> the candidate's voltage over that period
        k = int(math.floor((t - t0) / period + 1e-9))
        return float(volts[k]) if 0 <= k < len(volts) else 0.0

    half_substep = 0.5 * period / config.driver.settings.substeps  # the sim reads a push at each
    pushes = tuple(PushConfig(at=t0 + k * period - half_substep, torque=float(tau), duration=period)
                   for k, tau in enumerate(run["torque"]) if tau != 0.0)  # substep's start: no edge there
    readings: list[tuple[float, float]] = []

    class Probe:
        def poll(self, loop) -> None:
            readings.append((loop.alpha, loop.beta))

    session = build_session(sim_with(config, pushes=pushes), VirtualClock(), engage_at_once=True,
                            services=[Probe()])
    session.loop.driver._disturbance = disturbance  # the sim's input-disturbance source, played back
    session.run(rec.t[end] + 0.5 * period)
    got = np.array(readings[start:end + 1])
    first = session.loop.supervisor.first
    return {"readings_that_differ": int(np.sum(np.any(got != rec.readings[start:end + 1], axis=1))),
            "fault": first.reason if first is not None else None}


def case(config, at: float, window: float, branch: float, voltage: float, model, quantum: float) -> dict:
    """One freeze moment: the legitimate runs that branch off it `branch` s before the freeze and
    match its readings until `window` s after, replayed; and when the daemon's own rules fault it."""
    sim = config.driver.settings
    plant = sim.plant
    rec = record(config, at, at + window + 0.25)
    freeze = int(np.searchsorted(rec.t, at - 1e-9))
    start = max(0, int(np.searchsorted(rec.t, at - branch - 1e-9)))
    end = int(np.searchsorted(rec.t, at + window - 1e-9))
    out: dict = {"at": at}
    for name, torque_allowed in (("voltage_only", False), ("voltage_and_pendulum_torque", True)):
        run = (legitimate_run(rec, start, end, model, quantum, voltage, torque_allowed, REPLAY_MARGIN)
               or legitimate_run(rec, start, end, model, quantum, voltage, torque_allowed))
        out[name] = None if run is None else {
            "voltage_max_abs_V": run["voltage_V"],
            "pendulum_torque_max_abs_Nm": run["torque_Nm"],
            "torque_over_one_count_of_gravity": run["torque_Nm"] / gravity_per_count(plant, quantum),
            "replayed": replay(config, rec, run, start, end),
            "readings_compared": end - start + 1,
            "of_them_after_the_freeze": end - freeze + 1,
        }
    out["legitimate_run_ruled_out_after_s"] = ruled_out_after(rec, freeze, start, model, quantum, voltage,
                                                              config.period_s, window + 0.2)
    out["detected_after_s"] = detection(config, at, "frozen_pendulum_encoder")["detected_after_s"]
    return out


def ruled_out_after(rec: Record, freeze: int, start: int, model, quantum: float, voltage: float,
                    period: float, longest: float) -> float | None:
    """s after the freeze from which no legitimate run with a voltage disturbance within `voltage`
    (and no torque) gives the readings: the earliest any rule that tolerates such a disturbance could
    fault (bisection on the tick; None if one still exists `longest` s on)."""
    def exists(k: int) -> bool:
        return legitimate_run(rec, start, k, model, quantum, voltage, False) is not None

    lo, hi = freeze, min(len(rec.t) - 1, freeze + int(round(longest / period)))
    if exists(hi):
        return None
    while hi - lo > 1:  # exists(lo), not exists(hi)
        mid = (lo + hi) // 2
        lo, hi = (mid, hi) if exists(mid) else (lo, mid)
    return round(rec.t[hi] - rec.t[freeze], 4)


def gravity_per_count(plant, quantum: float) -> float:
    """N m: gravity's torque on the pendulum one count from upright, the scale for a torque."""
    return plant.pendulum_mass * plant.gravity * plant.pendulum_length / 2.0 * math.sin(quantum)


def summary(cases: list, window: float) -> dict:
    """How many freezes the daemon caught within the window, how many any rule could have, and
    how many none could have without faulting a working encoder under the voltage disturbance."""
    def proved(c: dict, name: str) -> bool:
        run = c[name]
        return run is not None and run["replayed"]["readings_that_differ"] == 0 and run["replayed"]["fault"] is None

    caught = [c for c in cases if c["detected_after_s"] is not None]
    late = [c for c in caught if c["legitimate_run_ruled_out_after_s"] is not None]
    return {
        "cases": len(cases),
        "detected_within_window": sum(1 for c in caught if c["detected_after_s"] <= window + 1e-9),
        "detected_after_s_max": max((c["detected_after_s"] for c in caught), default=None),
        "could_be_ruled_out_within_window": sum(
            1 for c in cases if c["legitimate_run_ruled_out_after_s"] is not None
            and c["legitimate_run_ruled_out_after_s"] <= window + 1e-9),
        "indistinguishable_through_window_voltage_only": [c["at"] for c in cases if proved(c, "voltage_only")],
        "detection_lag_behind_ruled_out_s_median": float(np.median(
            [c["detected_after_s"] - c["legitimate_run_ruled_out_after_s"] for c in late])) if late else None,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--window", type=float, default=0.3, help="s after the freeze the readings are compared")
    ap.add_argument("--voltage", type=float, default=0.5, help="V: the largest voltage disturbance allowed")
    ap.add_argument("--branch", type=float, default=0.5,
                    help="s before the freeze the legitimate run may begin to differ from the frozen one")
    ap.add_argument("--random", type=int, default=45, help="freeze moments drawn at random besides the fixed 15")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--at", type=float, action="append", help="only this freeze moment (s); again for more")
    args = ap.parse_args()
    from rip_daemon.run.session import with_sim_driver

    started = time.perf_counter()
    config = with_sim_driver(load_config(PAPER_SIM))
    sim = config.driver.settings
    quantum = 2.0 * math.pi / sim.encoder_counts_per_rev
    model = sampled_model(sim.plant, config.period_s, sim.substeps)
    draw = random.Random(args.seed)
    moments = args.at or list(FREEZE_AT) + sorted(round(draw.uniform(0.5, 39.5), 3) for _ in range(args.random))
    cases = [case(config, at, args.window, args.branch, args.voltage, model, quantum) for at in moments]
    print(json.dumps({
        "benchmark": "frozen_encoder_bound",
        "window_s": args.window,
        "voltage_disturbance_max_V": args.voltage,
        "branch_s": args.branch,
        "one_count_of_gravity_Nm": gravity_per_count(sim.plant, quantum),
        "cases": cases,
        "summary": summary(cases, args.window),
        "wall_s": round(time.perf_counter() - started, 1),
    }, indent=2))


if __name__ == "__main__":
    main()
