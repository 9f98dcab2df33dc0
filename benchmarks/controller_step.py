"""Benchmark: per-tick cost of ObserverLqrController (step + applied) next to a numpy-matrix version of the same law.

Inputs are the paper scenario's recorded encoder readings and reference (one 40-s run of the real
loop, repeated to --ticks). Both implementations see the same inputs, are first checked to give the
same u sequence, then timed per call with time.perf_counter_ns in alternating blocks.

    python benchmarks/controller_step.py [--ticks 100000] [--block 1000] [--config FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _recording import PAPER_SIM, estimator_gain, load, recorded_simulation  # noqa: E402

from hal import clamp_voltage  # noqa: E402
from rip_daemon.control.observer_lqr import ObserverLqrController  # noqa: E402
from rip_daemon.control.design import Design  # noqa: E402
from rip_daemon.run.session import design_from_config  # noqa: E402

TARGET_P99_US = 30.0
WARMUP_TICKS = 5000


class NumpyObserverLqr:
    """The same law written the straightforward way, with numpy matrices and vectors."""

    def __init__(self, design: Design, voltage_limit: float) -> None:
        self.K = np.array(design.K, dtype=float).reshape(1, 4)
        self.L = np.array(estimator_gain(design), dtype=float)
        self.Phi = np.array(design.Phi, dtype=float)
        self.Gamma_y = np.array(design.Gamma_y, dtype=float)
        self.Gamma_u = np.array(design.Gamma_u, dtype=float).reshape(2)
        self.limit = float(voltage_limit)
        self.eta = np.zeros(2)

    def step(self, alpha: float, beta: float, r: float) -> float:
        """x_hat = [y; eta + L y], u = sat(-K (x_hat - [r,0,0,0])), eta = Phi eta + Gy y + Gu u."""
        y = np.array([alpha, beta])
        x_hat = np.concatenate((y, self.eta + self.L @ y))
        u = clamp_voltage(float((-self.K @ (x_hat - np.array([r, 0.0, 0.0, 0.0])))[0]), self.limit)
        self.eta = self.Phi @ self.eta + self.Gamma_y @ y + self.Gamma_u * u
        return u


def recorded_inputs(config_path: Path, ticks: int) -> tuple[list[float], list[float], list[float]]:
    """(alpha, beta, r) per tick: the balancing ticks of one paper-scenario run, repeated to `ticks`."""
    _, tr = recorded_simulation(load(config_path))
    rows = [(a, b, r) for a, b, r, s in zip(tr.alpha, tr.beta, tr.r, tr.state) if s == "balancing"]
    rows = (rows * (ticks // len(rows) + 1))[:ticks]
    return [a for a, _, _ in rows], [b for _, b, _ in rows], [r for _, _, r in rows]


def plain_tick(ctrl: ObserverLqrController) -> Callable[[float, float, float], float]:
    """One tick of the loop's controller calls: step, then the applied voltage back (as the loop
    does when the driver applies exactly what was asked)."""
    step, applied = ctrl.step, ctrl.applied

    def tick(alpha: float, beta: float, r: float) -> float:
        u = step(alpha, beta, r)
        applied(u)
        return u

    return tick


def run_all(step: Callable[[float, float, float], float], alpha: Sequence[float], beta: Sequence[float],
            r: Sequence[float]) -> list[float]:
    """u for every tick, untimed."""
    return [step(a, b, ref) for a, b, ref in zip(alpha, beta, r)]


def timed_block(step: Callable[[float, float, float], float], alpha: Sequence[float], beta: Sequence[float],
                r: Sequence[float], start: int, stop: int, out: list[int]) -> None:
    """Time each call of ticks [start, stop) with perf_counter_ns, appending nanoseconds to `out`."""
    clock = time.perf_counter_ns
    append = out.append
    for i in range(start, stop):
        a, b, ref = alpha[i], beta[i], r[i]
        t0 = clock()
        step(a, b, ref)
        t1 = clock()
        append(t1 - t0)


def stats_us(ns: list[int]) -> dict[str, float]:
    """p50, p99, mean and max of per-call times, in microseconds."""
    a = np.asarray(ns, dtype=float) / 1000.0
    return {"p50_us": float(np.percentile(a, 50)), "p99_us": float(np.percentile(a, 99)),
            "mean_us": float(a.mean()), "max_us": float(a.max()), "calls": int(a.size)}


def timer_overhead_ns() -> float:
    """Median of two back-to-back perf_counter_ns calls (included in every figure, not subtracted)."""
    clock = time.perf_counter_ns
    samples = []
    for _ in range(20000):
        t0 = clock()
        t1 = clock()
        samples.append(t1 - t0)
    return float(np.median(samples))


def cpu_model() -> str:
    """The CPU model name from /proc/cpuinfo, or '' where there is none."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return ""


def main(argv: Sequence[str] | None = None) -> int:
    """Check both implementations agree, time them interleaved, print one JSON object."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=100_000, help="timed calls per implementation")
    parser.add_argument("--block", type=int, default=1000, help="ticks per block; blocks alternate")
    parser.add_argument("--config", type=Path, default=PAPER_SIM)
    args = parser.parse_args(argv)
    if args.ticks < 1 or args.block < 1:
        parser.error("--ticks and --block must be positive")

    config = load(args.config)
    design = design_from_config(config)
    limit = config.limits.voltage
    alpha, beta, r = recorded_inputs(args.config, args.ticks)

    # Honesty first: the same inputs must give the same u sequence.
    u_plain = run_all(plain_tick(ObserverLqrController(design, limit)), alpha, beta, r)
    u_numpy = run_all(NumpyObserverLqr(design, limit).step, alpha, beta, r)
    max_diff = max(abs(p - q) for p, q in zip(u_plain, u_numpy))
    assert max_diff <= 1e-9, f"the two implementations disagree: max |u difference| = {max_diff:g} V"
    saturated = sum(abs(u) >= limit for u in u_plain) / len(u_plain)

    warm = min(WARMUP_TICKS, args.ticks)
    for tick in (plain_tick(ObserverLqrController(design, limit)), NumpyObserverLqr(design, limit).step):
        timed_block(tick, alpha, beta, r, 0, warm, [])

    plain, numpy_impl = plain_tick(ObserverLqrController(design, limit)), NumpyObserverLqr(design, limit)
    ns_plain: list[int] = []
    ns_numpy: list[int] = []
    for n, start in enumerate(range(0, args.ticks, args.block)):
        stop = min(start + args.block, args.ticks)
        order = ((plain, ns_plain), (numpy_impl.step, ns_numpy))
        for step, out in (order if n % 2 == 0 else order[::-1]):
            timed_block(step, alpha, beta, r, start, stop, out)

    s_plain, s_numpy = stats_us(ns_plain), stats_us(ns_numpy)
    report = {
        "benchmark": "controller_step",
        "ticks": args.ticks,
        "block": args.block,
        "inputs": f"recorded encoder readings and r of {args.config.name} (run_simulation), repeated",
        "u_max_abs_difference_V": max_diff,
        "u_saturated_fraction": saturated,
        "plain": {"impl": "rip_daemon.control.observer_lqr.ObserverLqrController.step + .applied", **s_plain},
        "numpy": {"impl": "numpy matrices (K 1x4, L, Phi, Gamma_y 2x2, Gamma_u 2), saturation by "
                          "hal.clamp_voltage", **s_numpy},
        "ratio_numpy_over_plain": {"p50": s_numpy["p50_us"] / s_plain["p50_us"],
                                   "p99": s_numpy["p99_us"] / s_plain["p99_us"]},
        "target": {"plain_p99_us_max": TARGET_P99_US, "met": s_plain["p99_us"] <= TARGET_P99_US},
        "timer_overhead_ns_p50": timer_overhead_ns(),
        "python": sys.version.split()[0],
        "implementation": platform.python_implementation(),
        "numpy_version": np.__version__,
        "machine": {"processor": platform.processor(), "cpu_model": cpu_model(),
                    "machine": platform.machine(), "cpu_count": os.cpu_count()},
    }
    print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
