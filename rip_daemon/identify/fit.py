"""Fitting the model to recordings by simulation error (scipy.optimize.least_squares).

The recordings are cut into segments of 1.5 s that no late or missing sample crosses (the rows'
times say when each reading was taken); each is replayed from its start with the recorded
voltages (and the few before it, which a delay reaches), and the simulated angles are compared
with the readings tick by tick. A segment starts at its angles as read; its two starting rates,
which no sensor gives, are estimated with the plant: a local quadratic fit (Savitzky-Golay) of
the quantised angles is only the first guess, and its error, amplified along 1.5 s of replay,
used to bias the plant. The last quarter of the segments is held out: the fit of the plant never
sees it; each held-out segment is replayed with the fitted plant, only its own two starting
rates fitted (no sensor gives them), and that residual is the honest figure and what
`model_fits` judges (rip_daemon/identify/judge.py). Intervals: rip_daemon/identify/intervals.py;
benchmarks/identify_sim.py counts how often they hold the truth.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Optional, Sequence

import numpy as np
import scipy.optimize
import scipy.signal
import scipy.sparse

from furuta import FurutaParameters
from rip_daemon.identify.batch import lane_parameters, simulate_lanes
from rip_daemon.identify.intervals import jackknife_covariance, joint_covariance
from rip_daemon.identify.judge import ModelFits, judge, reading_floor
from rip_daemon.identify.model import (FITTED, HISTORY, MAX_DELAY_TICKS, NAMES, Effects, parameters_from,
                                       simulate_segment, theta_from)

SEGMENT_S = 1.5
HELD_OUT = 0.25
_RATE_CORRECTION_MAX = 5.0  # rad/s: the most a segment's starting rates may move from the first guess
_GLOBAL = len(NAMES)  # fit-vector entries shared by every segment; then two starting rates each
_I = {n: i for i, n in enumerate(NAMES)}
# least_squares is local, and the deadband and the delay make the cost non-convex: a fit that ends
# above RESTART_ABOVE times the readings' floor (a rig inside the model ends near 1) starts again
# from each of RESTARTS (deadband from above, delay longer), and the lowest residual is kept
RESTART_ABOVE = 1.3
RESTARTS = ((1.0, 0.3), (0.3, 1.0))
_NORMAL_95 = 1.959963984540054  # the standard normal's two-sided 95 % quantile


@dataclass(frozen=True)
class JointUncertainty:
    """The fit vector (log of the FITTED plant parameters, then EXTRA) with its covariance and
    the bounds the fit searched in: what `commission`'s check draws rigs from."""

    mean: np.ndarray
    covariance: np.ndarray
    lower: np.ndarray
    upper: np.ndarray

    def as_dict(self) -> dict[str, Any]:
        """identify --json's `covariance`."""
        return {"coordinates": list(NAMES), "log": list(FITTED), "mean": self.mean.tolist(),
                "matrix": self.covariance.tolist(), "lower": self.lower.tolist(), "upper": self.upper.tolist()}


@dataclass(frozen=True)
class Segment:
    start: int            # the recording's row the segment starts at
    x0: tuple[float, float, float, float]
    volts: np.ndarray
    measured: np.ndarray  # (n, 2): alpha, beta (unwrapped) after each tick
    history: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0))  # the HISTORY commands before volts[0] (a delay reaches them)


@dataclass(frozen=True)
class FitResult:
    plant: FurutaParameters                     # torque_constant: per commanded volt (g Kt)
    effects: Effects
    gain: float                                 # plant.torque_constant over the given one
    confidence: dict[str, tuple[float, float]]  # 95 % intervals
    residual_rms: dict[str, float]              # rad: "fit", "held_out"
    segments: tuple[int, int]                   # fitted, held out
    evaluations: int
    model_fits: ModelFits
    # the fit vector (rip_daemon.identify.model.NAMES) and its joint covariance for drawing rigs
    # (each plant parameter's +/-1.96 sd is its interval in `confidence`); None when not finite
    joint: Optional["JointUncertainty"] = None
    # each start the fit ran from: deadband, delay_ticks, fit_rms, evaluations, budget_spent
    # (least_squares stopped on max_nfev, not on a tolerance), chosen
    starts: tuple[dict[str, Any], ...] = ()

    @property
    def arm_coulomb(self) -> float:
        return self.effects.arm_coulomb

    @property
    def deadband(self) -> float:
        return self.effects.deadband


def segments_of(rows: Sequence[Sequence[float]], period_s: float, skip_s: float = 0.4) -> list[Segment]:
    """Cut one recording (t, alpha, beta, u rows) into replayable segments."""
    data = np.asarray(rows, dtype=float)
    if len(data) < 40:
        return []
    alpha, beta, u = data[:, 1], np.unwrap(data[:, 2]), data[:, 3]
    win = 11
    rates = [scipy.signal.savgol_filter(x, win, 2, deriv=1, delta=period_s) for x in (alpha, beta)]
    n = int(round(SEGMENT_S / period_s))
    # a sample more than a tenth of a period off its place breaks the replay: no segment crosses it
    irregular = np.abs(np.diff(data[:, 0]) - period_s) > 0.1 * period_s
    bad_until = np.concatenate([[0], np.cumsum(irregular)])  # irregular steps up to each sample
    out = []
    start = max(int(round(skip_s / period_s)), HISTORY)
    while start + n + 1 < len(data) - win:
        stop = start + n + 1
        reach = max(win // 2 + 1, HISTORY)  # the rate filter's half width, the delay's history
        if bad_until[min(stop + reach, len(data) - 1)] - bad_until[max(start - reach, 0)]:
            start += 1  # step past the gap (and the rate filter's reach) one sample at a time
            continue
        x0 = (float(alpha[start]), float(beta[start]), float(rates[0][start]), float(rates[1][start]))
        # u[k] is what was written after reading k: it acts from sample k to k+1 (without a delay)
        out.append(Segment(start, x0, u[start:start + n].copy(), np.column_stack([alpha, beta])[start + 1:stop],
                           u[start - HISTORY:start].copy()))
        start += n
    return out


def _replay(plant: FurutaParameters, effects: Effects, seg: Segment, rates: Sequence[float], period_s: float) -> np.ndarray:
    x0 = (seg.x0[0], seg.x0[1], seg.x0[2] + rates[0], seg.x0[3] + rates[1])
    sim = np.asarray(simulate_segment(plant, effects, x0, seg.volts, period_s, seg.history))
    return np.nan_to_num(sim - seg.measured, nan=10.0).ravel()


def _residuals(theta: np.ndarray, segments: Sequence[Segment], given: FurutaParameters, period_s: float) -> np.ndarray:
    """Simulated minus measured angles, every segment; theta is the plant's part, then (when it is
    longer) a correction to each segment's starting rates."""
    plant, effects = parameters_from(theta[:_GLOBAL], given)
    rates = theta[_GLOBAL:]
    return np.concatenate([_replay(plant, effects, seg, rates[2 * i:2 * i + 2] if rates.size else (0.0, 0.0), period_s)
                           for i, seg in enumerate(segments)])


def _step(x: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Forward-difference steps as scipy's 2-point scheme takes them (1e-4 of max(1, |x|)),
    turned back where a step would cross the upper bound."""
    h = 1e-4 * np.maximum(1.0, np.abs(x))
    return np.where(x + h > upper, -h, h)


def _jacobian(theta: np.ndarray, segments: Sequence[Segment], given: FurutaParameters, period_s: float,
              upper: np.ndarray, free_global: bool = True) -> np.ndarray:
    """The residuals' Jacobian by forward differences, every perturbed replay in one batch
    (rip_daemon/identify/batch.py): each segment under the parameters as they are, under each
    global parameter moved (when free_global), and with each of its own two rates moved."""
    g = len(segments)
    n = len(segments[0].volts)
    steps = _step(theta, upper)
    glob = theta[:_GLOBAL]
    rates = theta[_GLOBAL:].reshape(g, 2) if theta.size > _GLOBAL else np.zeros((g, 2))
    n_glob = _GLOBAL if free_global else 0
    variants = 1 + n_glob + 2  # per segment: as is, each global moved, each own rate moved
    thetas = np.repeat(glob[None, :], g * variants, axis=0)
    x0 = np.repeat(np.array([s.x0 for s in segments], dtype=float), variants, axis=0)
    x0[:, 2:] += np.repeat(rates, variants, axis=0)
    lane = np.arange(g) * variants
    for i in range(n_glob):
        thetas[lane + 1 + i, i] += steps[i]
    rate_steps = steps[_GLOBAL:].reshape(g, 2) if theta.size > _GLOBAL else np.full((g, 2), 1e-4)
    x0[lane + 1 + n_glob, 2] += rate_steps[:, 0]
    x0[lane + 2 + n_glob, 3] += rate_steps[:, 1]
    volts = np.repeat(np.array([s.volts for s in segments]), variants, axis=0)
    history = np.repeat(np.array([s.history for s in segments]), variants, axis=0)
    sim = simulate_lanes(lane_parameters(thetas, given), x0, volts, history, period_s)
    sim = np.nan_to_num(sim, nan=10.0).reshape(g, variants, 2 * n)
    base = sim[:, 0, :]
    cols = n_glob + 2 * g
    jac = np.zeros((g * 2 * n, cols))
    for k in range(g):
        rows = slice(k * 2 * n, (k + 1) * 2 * n)
        if n_glob:
            jac[rows, :n_glob] = ((sim[k, 1:1 + n_glob, :] - base[k]) / steps[:n_glob, None]).T
        for j in range(2):
            jac[rows, n_glob + 2 * k + j] = (sim[k, 1 + n_glob + j, :] - base[k]) / rate_steps[k, j]
    return jac


def held_out_residuals(plant: FurutaParameters, effects: Effects, held: Sequence[Segment], period_s: float,
                       given: FurutaParameters) -> np.ndarray:
    """The held-out segments replayed with the fitted plant, each with only its own two starting
    rates fitted (what no sensor gives; the plant is not refitted)."""
    if not held:
        return np.zeros(0)
    glob = np.array(theta_from(plant, effects))
    room = np.full(2 * len(held), _RATE_CORRECTION_MAX)
    upper = np.concatenate([np.full(_GLOBAL, np.inf), room])

    def fun(r: np.ndarray) -> np.ndarray:
        return np.concatenate([_replay(plant, effects, seg, r[2 * i:2 * i + 2], period_s) for i, seg in enumerate(held)])

    def jac(r: np.ndarray) -> np.ndarray:
        return _jacobian(np.concatenate([glob, r]), held, given, period_s, upper, free_global=False)

    res = scipy.optimize.least_squares(fun, np.zeros(2 * len(held)), jac=jac, bounds=(-room, room), max_nfev=30)
    return res.fun


def fit(recordings: Sequence[Sequence[Sequence[float]]], given: FurutaParameters, period_s: float,
        guess_coulomb: float = 0.001, guess_deadband: float = 0.1, max_nfev: int = 200,
        start: Optional[Effects] = None, restarts: Sequence[tuple[float, float]] = RESTARTS) -> FitResult:
    """Fit the free parameters (see rip_daemon.identify.model) starting from `given` (and `start`
    for the rig's effects, when given). A fit whose residual ends above RESTART_ABOVE floors is
    run again from each (deadband V, delay periods) of `restarts`; the lowest residual is kept."""
    segments: list[Segment] = []
    held: list[Segment] = []
    for rows in recordings:
        segs = segments_of(rows, period_s)
        cut = max(1, int(round(len(segs) * (1.0 - HELD_OUT))))
        segments += segs[:cut]
        held += segs[cut:]
    if len(segments) < 2:
        raise ValueError("the recordings are too short to fit (need at least 3 s of experiment)")
    start = start or Effects(arm_coulomb=guess_coulomb, arm_stiction=1.2 * guess_coulomb, stribeck_velocity=0.05,
                    deadband=guess_deadband,
                    deadband_negative=guess_deadband, offset=0.0, delay_ticks=0.3)
    plant0 = np.array(theta_from(given, start))[:len(FITTED)]
    rate_room = np.full(2 * len(segments), _RATE_CORRECTION_MAX)
    lower = np.concatenate([plant0 - math.log(3.0), [0.0, 0.0, 0.0, 0.0, 0.0, -0.5, 0.0], -rate_room])
    upper = np.concatenate([plant0 + math.log(3.0), [0.05, 0.05, 1.0, 3.0, 3.0, 0.5, MAX_DELAY_TICKS], rate_room])

    def solve(effects0: Effects) -> Any:
        theta0 = np.concatenate([theta_from(given, effects0), np.zeros(2 * len(segments))])
        return scipy.optimize.least_squares(lambda th: _residuals(th, segments, given, period_s), theta0,
                                            jac=lambda th: _jacobian(th, segments, given, period_s, upper),
                                            bounds=(lower, upper), x_scale="jac", max_nfev=max_nfev)

    floor = reading_floor(recordings)
    tried = [(start, solve(start))]
    if _rms(tried[0][1].fun) > RESTART_ABOVE * floor.rms:   # ended short: the deadband and delay are not convex
        for deadband, delay in restarts:
            other = dataclasses.replace(start, deadband=deadband, deadband_negative=deadband, delay_ticks=delay)
            tried.append((other, solve(other)))
    res = min((r for _, r in tried), key=lambda r: r.cost)
    starts = tuple({"deadband": e.deadband, "delay_ticks": e.delay_ticks, "fit_rms": _rms(r.fun),
                    "evaluations": int(r.nfev), "budget_spent": r.status == 0, "chosen": r is res}
                   for e, r in tried)
    plant, effects = parameters_from(res.x[:_GLOBAL], given)
    gain = plant.torque_constant / given.torque_constant
    rms_fit = _rms(res.fun)
    held_res = held_out_residuals(plant, effects, held, period_s, given)
    rms_held = _rms(held_res) if held_res.size else math.nan
    # the fitted residual is optimistic about the model (it was minimised); the held-out one is
    # not: the covariance is scaled by how much larger its mean square is (never narrowed)
    inflation = max(1.0, (rms_held / rms_fit) ** 2) if math.isfinite(rms_held) and rms_fit > 0 else 1.0
    confidence, joint_cov = _intervals(res, segments, gain, inflation)
    joint = (JointUncertainty(mean=res.x[:_GLOBAL].copy(), covariance=joint_cov, lower=lower[:_GLOBAL].copy(),
                              upper=upper[:_GLOBAL].copy()) if joint_cov is not None else None)
    fits = judge(rms_held, rms_fit, floor, effects, at_delay_bound=effects.delay_ticks >= MAX_DELAY_TICKS - 1e-3)
    return FitResult(plant=plant, effects=_reported(effects), gain=gain, confidence=confidence,
                     residual_rms={"fit": rms_fit, "held_out": rms_held, "floor": floor.rms},
                     segments=(len(segments), len(held)), evaluations=sum(t["evaluations"] for t in starts),
                     model_fits=fits, joint=joint, starts=starts)


def _rms(residuals: np.ndarray) -> float:
    return float(np.sqrt(np.mean(residuals ** 2)))


def _reported(e: Effects) -> Effects:
    """Values below what any rig has reported as none."""
    return Effects(arm_coulomb=e.arm_coulomb if e.arm_coulomb > 1e-7 else 0.0,
                   arm_stiction=e.arm_stiction if e.arm_stiction > 1e-7 else 0.0,
                   stribeck_velocity=e.stribeck_velocity,
                   deadband=e.deadband if e.deadband > 1e-4 else 0.0,
                   deadband_negative=e.deadband_negative if e.deadband_negative > 1e-4 else 0.0,
                   offset=e.offset, delay_ticks=e.delay_ticks)


def _exp(v: float) -> float:
    """exp, infinite rather than an overflow (an interval that wide says the data do not pin it)."""
    return math.exp(v) if v < 700.0 else math.inf


def _intervals(res: Any, segments: Sequence[Segment], gain: float,
               inflation: float = 1.0) -> tuple[dict[str, tuple[float, float]], Optional[np.ndarray]]:
    """95 % intervals of every reported quantity (the fit vector's, and the gain, the stiction and
    the motor-side offset derived from it), and the fit vector's joint covariance for drawing
    (intervals.joint_covariance), scaled so that a normal's +/-1.96 sd is the interval's Student t
    quantile; None when an entry is not finite."""
    jac = res.jac.toarray() if scipy.sparse.issparse(res.jac) else np.asarray(res.jac)
    rows, cols, row = [], [], 0
    for i, seg in enumerate(segments):
        rows.append(slice(row, row + 2 * len(seg.volts)))
        cols.append(slice(_GLOBAL + 2 * i, _GLOBAL + 2 * i + 2))
        row += 2 * len(seg.volts)
    cov, q, textbook = jackknife_covariance(jac, res.fun, rows, cols, _GLOBAL, res.fun.size - res.x.size)
    cov = cov * inflation
    x = res.x
    sd = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    out: dict[str, tuple[float, float]] = {}
    for name in FITTED:
        i = _I[name]
        out[name] = (_exp(x[i] - q * sd[i]), _exp(x[i] + q * sd[i]))
    for name in ("arm_coulomb", "stribeck_velocity", "deadband", "deadband_negative", "delay_ticks"):
        i = _I[name]
        out[name] = (float(max(x[i] - q * sd[i], 0.0)), float(x[i] + q * sd[i]))
    c, s = _I["arm_coulomb"], _I["stiction_excess"]
    stiction, sd_st = x[c] + x[s], math.sqrt(max(cov[c, c] + cov[s, s] + 2 * cov[c, s], 0.0))
    out["arm_stiction"] = (float(max(stiction - q * sd_st, 0.0)), float(stiction + q * sd_st))
    k = _I["torque_constant"]
    out["gain"] = (gain * _exp(-q * sd[k]), gain * _exp(q * sd[k]))
    o = _I["offset"]  # motor volts = g * commanded offset; by the delta method with log(g Kt)
    motor = gain * x[o]
    sd_motor = gain * math.sqrt(max(cov[o, o] + x[o] ** 2 * cov[k, k] + 2 * x[o] * cov[o, k], 0.0))
    out["offset"] = (float(motor - q * sd_motor), float(motor + q * sd_motor))
    joint = joint_covariance(cov, textbook) * (q / _NORMAL_95) ** 2
    return out, joint if np.all(np.isfinite(joint)) else None


def describe(result: FitResult, given: Optional[FurutaParameters] = None) -> dict[str, Any]:
    """The `identify --json` object."""
    from rip_daemon.jsonable import plain

    p, e = result.plant, result.effects
    kt_over_r = p.torque_constant / p.armature_resistance
    return plain({
        "plant": {f: getattr(p, f) for f in p.__dataclass_fields__},
        "friction": {"arm_coulomb": e.arm_coulomb, "arm_stiction": e.arm_stiction,
                     "stribeck_velocity": e.stribeck_velocity},
        "amplifier": {"deadband": e.deadband, "deadband_negative": e.deadband_negative, "gain": result.gain,
                      "offset": result.gain * e.offset},
        "delay_ticks": e.delay_ticks,
        "compensation": {"deadband": 0.5 * (e.deadband + e.deadband_negative), "coulomb": e.arm_coulomb / kt_over_r},
        "confidence": {k: list(v) for k, v in result.confidence.items()},
        "covariance": result.joint.as_dict() if result.joint is not None else None,
        "residual_rms": result.residual_rms,
        "model_fits": {"value": result.model_fits.value, "reason": result.model_fits.reason},
        "segments": {"fitted": result.segments[0], "held_out": result.segments[1]},
        "evaluations": result.evaluations,
        "starts": list(result.starts),
        "given": ["pendulum_mass", "back_emf_constant", "armature_resistance", "gravity"],
        "gain_relative_to": {"torque_constant": p.torque_constant / result.gain},
    })
