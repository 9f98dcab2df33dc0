"""Benchmark: holding a setpoint on a frictional arm behind a deadband (issue 10 section 2).

The paper's LQR after a 1 rad step, on the ideal plant and on a rig with 0.003 N m arm Coulomb
friction and a 0.65 V amplifier deadband (`driver.sim.friction`, `amplifier`), with and without
integral action and compensation. For each: the largest true arm error and the arm's peak to
peak over the second from 6.5 s to 7.5 s after the step (the limit cycle), the same from the
readings, and the pendulum's largest |beta|. Lockstep sim, 2048-count encoders (and, to show
what the encoders' quantisation alone costs, the ideal plant and the compensated rig again at
8192 counts, and the ideal plant's error in every 1 s window after the step). Prints JSON.

    python benchmarks/friction_compensation.py
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from hal.sim.config import AmplifierConfig, FrictionConfig  # noqa: E402
from rip_daemon.config import CompensationConfig, IntegralConfig, load_config  # noqa: E402
from rip_daemon.control.compensation import Compensation  # noqa: E402
from rip_daemon.control.observer_lqr import ObserverLqrController  # noqa: E402
from rip_daemon.run.clock import VirtualClock  # noqa: E402
from rip_daemon.run.session import build_session, with_sim_driver  # noqa: E402

PAPER_SIM = REPO / "config" / "paper-sim.yaml"
WINDOW = (6.5, 7.5)
FRICTION = FrictionConfig(arm_coulomb=0.003)
DEADBAND = AmplifierConfig(deadband=0.65)
COULOMB_V = 0.003 * 8.4 / 0.042  # the friction torque in stall volts, Rm / Kt of Table 1: 0.6 V
DISTURBANCE_POLE = -60.0  # 1/s: config/friction-sim.yaml's; the best of -5 to -120 in a sweep


class VelocitySignOnly(Compensation):
    """What was tried first: Coulomb feedforward from the rate estimate's sign only."""

    def __call__(self, u_law: float, alpha_dot_hat: float) -> float:
        u = u_law + (math.copysign(self._coulomb, alpha_dot_hat) if abs(alpha_dot_hat) >= self._band else 0.0)
        return u + math.copysign(self._deadband, u) if u else u


class KalmanLqr:
    """What was tried against the quantisation: a steady-state Kalman filter over all four states
    (measurement noise the counts' q^2/12, process noise 0.05 V at the input) in place of the
    reduced-order observer, which passes the quantised angles straight to the law. Same K, same
    compensation, same saturation; a `Controller` for the loop."""

    def __init__(self, design, limit: float, compensation: CompensationConfig | None,
                 counts_per_rev: int = 2048, input_noise_v: float = 0.05) -> None:
        import numpy as np
        import scipy.linalg

        self._np = np
        self.ad, self.bd, self.k = design.Ad, design.Bd.ravel(), design.K.ravel()
        c = np.eye(2, 4)
        q = 2.0 * math.pi / counts_per_rev
        w = np.outer(self.bd, self.bd) * input_noise_v ** 2 + np.eye(4) * 1e-12
        v = np.eye(2) * q * q / 12.0
        p = scipy.linalg.solve_discrete_are(self.ad.T, c.T, w, v)
        self.gain = p @ c.T @ np.linalg.inv(c @ p @ c.T + v)   # the measurement update
        self.c, self.x, self.limit = c, np.zeros(4), limit
        self.compensate = Compensation(compensation) if compensation is not None else None
        self.feedforward = self.u = 0.0
        self.alpha_dot_hat = self.beta_dot_hat = 0.0
        self.saturated = False

    def reset(self, alpha: float, beta: float, alpha_dot: float = 0.0, beta_dot: float = 0.0) -> None:
        self.x = self._np.array([alpha, beta, alpha_dot, beta_dot])

    def step(self, alpha, beta, r, enabled=True, swinging_up=False, nominal=None) -> float:
        self.x = self.x + self.gain @ (self._np.array([alpha, beta]) - self.c @ self.x)
        self.alpha_dot_hat, self.beta_dot_hat = float(self.x[2]), float(self.x[3])
        if not enabled or swinging_up:
            self.u = self.feedforward = 0.0
            return 0.0
        u_law = -float(self.k @ (self.x - self._np.array([r, 0.0, 0.0, 0.0])))
        raw = self.compensate(u_law, self.alpha_dot_hat) if self.compensate else u_law
        self.u = max(-self.limit, min(self.limit, raw))
        self.saturated, self.feedforward = self.u != raw, raw - u_law
        return self.u

    def applied(self, u: float) -> None:
        u = u if math.isfinite(u) else self.u
        self.x = self.ad @ self.x + self.bd * (u - self.feedforward)


def run_rig(base, steps: tuple, seconds: float, *, rig: bool, integral: float | None = None,
            compensation: CompensationConfig | None = None, naive: bool = False, kalman: bool = False,
            lead: float | None = None, counts: int | None = None, delay_ticks: int = 0):
    """One lockstep run of `steps` on the ideal plant or (`rig`) the frictional one; the rows
    (t, r, true alpha, true beta, alpha as read) and the session. `lead` (periods) replaces the
    controller's prediction of the arm rate for the friction's direction (0: the rate estimate
    itself, as before the prediction)."""
    ctl = dataclasses.replace(base.controller, integral=IntegralConfig(integral) if integral else None,
                              compensation=compensation)
    config = dataclasses.replace(base, controller=ctl, reference=dataclasses.replace(base.reference, steps=steps))
    changes: dict = {"friction": FRICTION, "amplifier": DEADBAND} if rig else {}
    if counts is not None:
        changes["encoder_counts_per_rev"] = counts
    if delay_ticks:
        changes["delay_ticks"] = delay_ticks
    config = with_sim_driver(config)
    sim = dataclasses.replace(config.driver.settings, **changes)
    config = dataclasses.replace(config, driver=dataclasses.replace(config.driver, sections={"sim": sim}))
    rows: list[tuple[float, float, float, float, float]] = []

    class Probe:
        def poll(self, loop) -> None:
            truth = loop.driver.ground_truth()
            rows.append((loop.t, loop.r, truth[0], truth[1], loop.alpha))

    factory = None
    if kalman:
        def factory(design, limit):
            return KalmanLqr(design, limit, compensation)
    if naive or lead is not None:
        def factory(design, limit):
            c = ObserverLqrController(design, limit, compensation=compensation)
            if naive:
                c._compensate = VelocitySignOnly(compensation)  # the benchmark may reach in; the daemon may not
            if lead is not None:
                c.switch_lead = lead * design.period_s
            return c
    s = build_session(config, VirtualClock(), engage_at_once=True, services=[Probe()], controller_factory=factory)
    s.run(seconds)
    return rows, s


def case(base, *, rig: bool, seconds: float = 8.0, windows: tuple[float, ...] = (), **law) -> dict:
    """A 1 rad step at t = 0 (`law`: run_rig's options): the figures over the goal's window."""
    step = dataclasses.replace(base.reference.steps[0], at=0.0, amplitude=1.0)
    rows, s = run_rig(base, (step,), seconds, rig=rig, **law)
    window = [r for r in rows if WINDOW[0] <= r[0] <= WINDOW[1] + 1e-9]
    true_alpha = [r[2] for r in window]
    read_alpha = [r[4] for r in window]
    out = {
        "fault": s.loop.supervisor.first_fault,
        "max_true_error_rad": round(max(abs(r[2] - r[1]) for r in window), 4),
        "true_peak_to_peak_rad": round(max(true_alpha) - min(true_alpha), 4),
        "max_read_error_rad": round(max(abs(r[4] - r[1]) for r in window), 4),
        "read_peak_to_peak_rad": round(max(read_alpha) - min(read_alpha), 4),
        "max_abs_beta_rad": round(max(abs(r[3]) for r in rows), 4),
        "K_i": round(s.design.K_i, 4),
    }
    if windows:  # the largest true error in each 1 s window starting at these times
        out["max_true_error_by_window_rad"] = {
            f"{lo:g}-{lo + 1:g} s": round(max(abs(r[2] - r[1]) for r in rows if lo <= r[0] <= lo + 1 + 1e-9), 4)
            for lo in windows}
    return out


def beta_by_step(base, *, rig: bool, compensation: CompensationConfig | None = None,
                 lead: float | None = None) -> list[float]:
    """The largest |beta| in the 3 s after each of four 1 rad steps (up at 0 s, down at 10, up at
    20, down at 30): the first starts from rest, the others from wherever the hunting left the
    arm, so one transient peak is not the whole story."""
    steps = tuple(dataclasses.replace(base.reference.steps[0], at=10.0 * k, amplitude=(-1.0) ** k) for k in range(4))
    rows, _ = run_rig(base, steps, 40.0, rig=rig, compensation=compensation, lead=lead)
    return [round(max(abs(r[3]) for r in rows if at <= r[0] <= at + 3.0), 4) for at in (0.0, 10.0, 20.0, 30.0)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.parse_args()
    base = load_config(PAPER_SIM)
    started = time.perf_counter()
    exact = CompensationConfig(deadband=0.65, coulomb=COULOMB_V)
    with_observer = dataclasses.replace(exact, disturbance_pole=DISTURBANCE_POLE)
    every_second = tuple(1.5 + k for k in range(10))
    cases = {
        "plain LQR, ideal plant": case(base, rig=False, seconds=12.0, windows=every_second),
        "plain LQR, ideal plant, 8192-count encoders": case(base, rig=False, counts=8192),
        "plain LQR": case(base, rig=True),
        "integral, weight 1": case(base, rig=True, integral=1.0),
        "integral, weight 10": case(base, rig=True, integral=10.0),
        "integral, weight 50": case(base, rig=True, integral=50.0),
        # what came before the rate prediction and the disturbance observer (lead 0: the estimate's sign)
        "compensation, velocity sign only, no lead": case(base, rig=True, compensation=exact, naive=True, lead=0.0),
        "compensation, no lead": case(base, rig=True, compensation=exact, lead=0.0),
        "compensation 8 % over (0.65 V, deadband 0.70 V), no lead": case(
            base, rig=True, compensation=CompensationConfig(deadband=0.70, coulomb=0.65), lead=0.0),
        "compensation": case(base, rig=True, compensation=exact),
        "compensation, lead 1 period": case(base, rig=True, compensation=exact, lead=1.0),
        "compensation, 75 % of the friction": case(base, rig=True, compensation=dataclasses.replace(
            exact, coulomb=0.75 * COULOMB_V)),
        "compensation, band 0.1 rad/s": case(base, rig=True, compensation=dataclasses.replace(exact, band=0.1)),
        # the friction observer: the observer also estimates an input disturbance, the law cancels it
        "compensation + disturbance observer": case(base, rig=True, compensation=with_observer, seconds=12.0,
                                                    windows=every_second),
        "compensation + disturbance observer, pole -30": case(base, rig=True, compensation=dataclasses.replace(
            with_observer, disturbance_pole=-30.0)),
        "compensation + disturbance observer, pole -120": case(base, rig=True, compensation=dataclasses.replace(
            with_observer, disturbance_pole=-120.0)),
        "compensation + disturbance observer, no lead": case(base, rig=True, compensation=with_observer, lead=0.0),
        "compensation + disturbance observer, lead 1 period": case(base, rig=True, compensation=with_observer,
                                                                   lead=1.0),
        "compensation + disturbance observer, lead 2 periods": case(base, rig=True, compensation=with_observer,
                                                                    lead=2.0),
        "compensation + disturbance observer, lead 3 periods": case(base, rig=True, compensation=with_observer,
                                                                    lead=3.0),
        "compensation + disturbance observer, 75 % of the friction": case(
            base, rig=True, compensation=dataclasses.replace(with_observer, coulomb=0.75 * COULOMB_V)),
        "compensation + disturbance observer, 110 % of the friction": case(
            base, rig=True, compensation=dataclasses.replace(with_observer, coulomb=1.1 * COULOMB_V)),
        "compensation + disturbance observer, deadband 0.55 V": case(
            base, rig=True, compensation=dataclasses.replace(with_observer, deadband=0.55)),
        "compensation + disturbance observer, deadband 0.75 V": case(
            base, rig=True, compensation=dataclasses.replace(with_observer, deadband=0.75)),
        "plain LQR, ideal plant, readings 1 tick late": case(base, rig=False, delay_ticks=1),
        "compensation, readings 1 tick late": case(base, rig=True, compensation=exact, delay_ticks=1),
        "compensation + disturbance observer, readings 1 tick late": case(base, rig=True, compensation=with_observer,
                                                                          delay_ticks=1),
        "disturbance observer alone, deadband only": case(base, rig=True, compensation=dataclasses.replace(
            with_observer, coulomb=0.0)),
        "integral 10 + compensation": case(base, rig=True, integral=10.0, compensation=exact),
        "integral 1 + compensation": case(base, rig=True, integral=1.0, compensation=exact),
        "compensation, 8192-count encoders": case(base, rig=True, compensation=exact, counts=8192),
        "plain LQR, ideal plant, Kalman filter for the observer": case(base, rig=False, kalman=True),
        "compensation, Kalman filter for the observer": case(base, rig=True, compensation=exact, kalman=True),
    }
    ideal_beta = cases["plain LQR, ideal plant"]["max_abs_beta_rad"]
    for name, c in cases.items():
        if "8192" in name:  # the goal is set for the 2048-count encoders
            c["meets_goal"] = None
            continue
        c["meets_goal"] = (c["fault"] is None and c["max_true_error_rad"] <= 0.01
                           and c["true_peak_to_peak_rad"] < 0.02 and c["max_abs_beta_rad"] <= ideal_beta)
    by_step = {
        "plain LQR, ideal plant": beta_by_step(base, rig=False),
        "compensation, no lead": beta_by_step(base, rig=True, compensation=exact, lead=0.0),
        "compensation": beta_by_step(base, rig=True, compensation=exact),
        "compensation + disturbance observer, no lead": beta_by_step(base, rig=True, compensation=with_observer,
                                                                     lead=0.0),
        "compensation + disturbance observer": beta_by_step(base, rig=True, compensation=with_observer),
        "compensation + disturbance observer, lead 1 period": beta_by_step(base, rig=True,
                                                                           compensation=with_observer, lead=1.0),
    }
    print(json.dumps({"benchmark": "friction_compensation", "window_after_step_s": WINDOW,
                      "max_abs_beta_by_step_rad": by_step,
                      "rig": {"arm_coulomb_nm": FRICTION.arm_coulomb, "deadband_v": DEADBAND.deadband},
                      "compensation_coulomb_v": COULOMB_V, "cases": cases,
                      "wall_s": round(time.perf_counter() - started, 1)}, indent=2))


if __name__ == "__main__":
    main()
