"""Fitting the model to recordings by simulation error (scipy.optimize.least_squares).

The recordings are cut into segments of 1.5 s that no late or missing sample crosses (the rows'
times say when each reading was taken); each is replayed from its start with the recorded
voltages, and the simulated angles are compared with the readings tick by tick. A segment starts
at its angles as read; its two starting rates, which no sensor gives, are estimated with the
plant: a local quadratic fit (Savitzky-Golay) of the quantised angles is only the first guess,
and its error, amplified along 1.5 s of replay, used to bias the plant (a 3.2 % [A B] error on
one benchmark rig, 1.4 % with the rates fitted). The last quarter of the segments is held out:
the fit never sees it, it is replayed from the first-guess rates, and its residual is the honest
figure. Confidence intervals come from the Jacobian at the optimum, the starting rates counted
as free, with the segments as independent clusters (a sandwich estimate: a segment's residuals
are correlated in time); benchmarks/identify_sim.py counts how often they hold the truth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np
import scipy.optimize
import scipy.signal
import scipy.sparse
import scipy.stats

from furuta import FurutaParameters
from rip_daemon.identify.model import EXTRA, FITTED, NAMES, parameters_from, simulate_segment, theta_from

SEGMENT_S = 1.5
HELD_OUT = 0.25
_RATE_CORRECTION_MAX = 5.0  # rad/s: the most a segment's starting rates may move from the first guess
_GLOBAL = len(NAMES)  # fit-vector entries shared by every segment; then two starting rates each


@dataclass(frozen=True)
class Segment:
    start: int            # the recording's row the segment starts at
    x0: tuple[float, float, float, float]
    volts: np.ndarray
    measured: np.ndarray  # (n, 2): alpha, beta (unwrapped) after each tick


@dataclass(frozen=True)
class FitResult:
    plant: FurutaParameters
    arm_coulomb: float
    deadband: float
    confidence: dict[str, tuple[float, float]]  # 95 % intervals
    residual_rms: dict[str, float]              # rad: "fit", "held_out"
    segments: tuple[int, int]                   # fitted, held out
    evaluations: int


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
    start = int(round(skip_s / period_s))
    while start + n + 1 < len(data) - win:
        stop = start + n + 1
        reach = win // 2 + 1  # the rate filter's half width
        if bad_until[min(stop + reach, len(data) - 1)] - bad_until[max(start - reach, 0)]:
            start += 1  # step past the gap (and the rate filter's reach) one sample at a time
            continue
        x0 = (float(alpha[start]), float(beta[start]), float(rates[0][start]), float(rates[1][start]))
        # u[k] is what was written after reading k: it acts from sample k to k+1
        out.append(Segment(start, x0, u[start:start + n].copy(), np.column_stack([alpha, beta])[start + 1:stop]))
        start += n
    return out


def _residuals(theta: np.ndarray, segments: Sequence[Segment], given: FurutaParameters, period_s: float) -> np.ndarray:
    """Simulated minus measured angles, every segment; theta is the plant's part, then (when it is
    longer) a correction to each segment's starting rates."""
    plant, coulomb, deadband = parameters_from(theta[:_GLOBAL], given)
    rates = theta[_GLOBAL:]
    parts = []
    for i, seg in enumerate(segments):
        x0 = seg.x0
        if rates.size:
            x0 = (x0[0], x0[1], x0[2] + rates[2 * i], x0[3] + rates[2 * i + 1])
        sim = np.asarray(simulate_segment(plant, coulomb, deadband, x0, seg.volts, period_s))
        parts.append(np.nan_to_num(sim - seg.measured, nan=10.0).ravel())
    return np.concatenate(parts)


def _sparsity(segments: Sequence[Segment]) -> scipy.sparse.lil_matrix:
    """Which residuals each fit-vector entry moves: the plant's all of them, a segment's rates
    only that segment's (so one finite-difference pass perturbs every segment's rates at once)."""
    out = scipy.sparse.lil_matrix((sum(2 * len(s.volts) for s in segments), _GLOBAL + 2 * len(segments)), dtype=int)
    row = 0
    for i, seg in enumerate(segments):
        n = 2 * len(seg.volts)
        out[row:row + n, :_GLOBAL] = 1
        out[row:row + n, _GLOBAL + 2 * i:_GLOBAL + 2 * i + 2] = 1
        row += n
    return out


def fit(recordings: Sequence[Sequence[Sequence[float]]], given: FurutaParameters, period_s: float,
        guess_coulomb: float = 0.001, guess_deadband: float = 0.1) -> FitResult:
    """Fit the free parameters (see rip_daemon.identify.model) starting from `given`."""
    segments: list[Segment] = []
    held: list[Segment] = []
    for rows in recordings:
        segs = segments_of(rows, period_s)
        cut = max(1, int(round(len(segs) * (1.0 - HELD_OUT))))
        segments += segs[:cut]
        held += segs[cut:]
    if len(segments) < 2:
        raise ValueError("the recordings are too short to fit (need at least 3 s of experiment)")
    theta0 = np.array(theta_from(given, guess_coulomb, guess_deadband))
    rate_room = np.full(2 * len(segments), _RATE_CORRECTION_MAX)
    lower = np.concatenate([theta0[:len(FITTED)] - math.log(3.0), [0.0, 0.0], -rate_room])
    upper = np.concatenate([theta0[:len(FITTED)] + math.log(3.0), [0.05, 3.0], rate_room])
    theta0 = np.concatenate([theta0, np.zeros(2 * len(segments))])
    res = scipy.optimize.least_squares(_residuals, theta0, bounds=(lower, upper), x_scale="jac",
                                       diff_step=1e-4, jac_sparsity=_sparsity(segments),
                                       args=(segments, given, period_s), max_nfev=200)
    plant, coulomb, deadband = parameters_from(res.x[:_GLOBAL], given)
    coulomb = coulomb if coulomb > 1e-7 else 0.0      # below what any rig has: report none
    deadband = deadband if deadband > 1e-4 else 0.0
    sigma, quantile = _segment_robust_sigma(res, segments)
    confidence: dict[str, tuple[float, float]] = {}
    for i, name in enumerate(NAMES):
        if name in EXTRA:
            confidence[name] = (float(max(res.x[i] - quantile * sigma[i], 0.0)), float(res.x[i] + quantile * sigma[i]))
        else:
            confidence[name] = (float(math.exp(res.x[i] - quantile * sigma[i])),
                                float(math.exp(res.x[i] + quantile * sigma[i])))
    rms_fit = float(np.sqrt(np.mean(res.fun ** 2)))
    rms_held = float(np.sqrt(np.mean(_residuals(res.x[:_GLOBAL], held, given, period_s) ** 2))) if held else math.nan
    return FitResult(plant=plant, arm_coulomb=coulomb, deadband=deadband, confidence=confidence,
                     residual_rms={"fit": rms_fit, "held_out": rms_held}, segments=(len(segments), len(held)),
                     evaluations=int(res.nfev))


def _segment_robust_sigma(res: Any, segments: Sequence[Segment]) -> tuple[np.ndarray, float]:
    """Standard errors of the plant's part of the fit, and the two-sided 95 % quantile to use.

    A replayed segment's residuals are strongly correlated in time, so the textbook s^2 (J'J)^-1
    is far too narrow (on the benchmark rigs it missed the truth most of the time). The segments
    are taken as independent clusters instead: the sandwich (J'J)^-1 (sum_g J_g' r_g r_g' J_g)
    (J'J)^-1, scaled by G / (G - 1), with Student's t on G - 1 degrees of freedom. The G scores
    sum to zero at the optimum, so the middle matrix has rank G - 1 at most: with few segments
    some combination of the parameters gets no spread at all. Each parameter therefore takes the
    larger of that and the textbook figure (more recordings, `--from` several, give more)."""
    jac = res.jac.toarray() if scipy.sparse.issparse(res.jac) else np.asarray(res.jac)
    clusters = len(segments)
    try:
        bread = np.linalg.inv(jac.T @ jac)
    except np.linalg.LinAlgError:
        return np.full(_GLOBAL, np.inf), math.inf
    meat = np.zeros_like(bread)
    row = 0
    for seg in segments:
        rows = slice(row, row + 2 * len(seg.volts))
        score = jac[rows].T @ res.fun[rows]
        meat += np.outer(score, score)
        row = rows.stop
    cov = bread @ meat @ bread * clusters / max(clusters - 1, 1)
    textbook = bread * (2.0 * res.cost / max(1, res.fun.size - res.x.size))
    sigma = np.sqrt(np.clip(np.maximum(np.diag(cov), np.diag(textbook)), 0.0, None))[:_GLOBAL]
    return sigma, float(scipy.stats.t.ppf(0.975, max(clusters - 1, 1)))


def describe(result: FitResult) -> dict[str, Any]:
    """The `identify --json` object."""
    from rip_daemon.jsonable import plain

    p = result.plant
    kt_over_r = p.torque_constant / p.armature_resistance
    return plain({
        "plant": {f: getattr(p, f) for f in p.__dataclass_fields__},
        "friction": {"arm_coulomb": result.arm_coulomb},
        "amplifier": {"deadband": result.deadband},
        "compensation": {"deadband": result.deadband, "coulomb": result.arm_coulomb / kt_over_r},
        "confidence": {k: list(v) for k, v in result.confidence.items()},
        "residual_rms": result.residual_rms,
        "segments": {"fitted": result.segments[0], "held_out": result.segments[1]},
        "evaluations": result.evaluations,
        "given": ["pendulum_mass", "back_emf_constant", "armature_resistance", "gravity"],
    })
