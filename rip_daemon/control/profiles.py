"""Rest-to-rest move profiles for the arm: position, velocity and acceleration on a time grid.

- `min_jerk`: the quintic 10 s^3 - 15 s^4 + 6 s^5 (s = t / T), with T the shortest that keeps
  the peak velocity (1.875 D / T) and acceleration (5.774 D / T^2) within the limits.
- `s_curve`: the jerk-limited (7-phase) profile: jerk +/-j until the acceleration limit, hold,
  back to 0 at the velocity limit, cruise, and the mirror image to rest. When the distance is too
  short to reach the velocity limit, the cruise speed is lowered (bisection) until it fits.
"""

from __future__ import annotations

import math

import numpy as np

_MIN_JERK_PEAK_V = 1.875                 # max of d/ds (10 s^3 - 15 s^4 + 6 s^5)
_MIN_JERK_PEAK_A = 10.0 / math.sqrt(3.0)  # max of its second derivative, 5.774


def min_jerk_duration(distance: float, v_max: float, a_max: float) -> float:
    d = abs(distance)
    return max(_MIN_JERK_PEAK_V * d / v_max, math.sqrt(_MIN_JERK_PEAK_A * d / a_max))


def min_jerk(distance: float, v_max: float, a_max: float, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(position, velocity, acceleration) from 0 to `distance`, sampled every dt, ending at rest."""
    T = min_jerk_duration(distance, v_max, a_max)
    t = np.arange(int(math.ceil(T / dt)) + 1) * dt
    s = np.clip(t / T, 0.0, 1.0)
    pos = distance * (10 * s**3 - 15 * s**4 + 6 * s**5)
    vel = distance / T * (30 * s**2 - 60 * s**3 + 30 * s**4)
    acc = distance / T**2 * (60 * s - 180 * s**2 + 120 * s**3)
    return pos, vel, acc


def _accel_phase(v: float, a_max: float, j_max: float) -> tuple[float, float]:
    """(time to ramp the jerk, whole time) to go from rest to speed v."""
    if v * j_max >= a_max * a_max:
        tj = a_max / j_max
        return tj, tj + v / a_max
    tj = math.sqrt(v / j_max)
    return tj, 2.0 * tj


def s_curve(distance: float, v_max: float, a_max: float, j_max: float,
            dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(position, velocity, acceleration) of the jerk-limited move, sampled every dt."""
    d = abs(distance)
    sign = 1.0 if distance >= 0 else -1.0
    v = v_max
    if v * _accel_phase(v, a_max, j_max)[1] > d:  # accelerating and braking at v would overshoot
        lo, hi = 0.0, v_max
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if mid * _accel_phase(mid, a_max, j_max)[1] <= d else (lo, mid)
        v = lo
    tj, ta = _accel_phase(v, a_max, j_max)
    tv = (d - v * ta) / v if v > 0 else 0.0
    # the jerk, phase by phase: +j, 0, -j, cruise, -j, 0, +j
    phases = [(tj, j_max), (ta - 2 * tj, 0.0), (tj, -j_max), (max(tv, 0.0), 0.0),
              (tj, -j_max), (ta - 2 * tj, 0.0), (tj, j_max)]
    edges = np.cumsum([0.0] + [p[0] for p in phases])
    total = edges[-1]
    # integrate the piecewise-constant jerk exactly at each phase edge, then in each phase
    t = np.arange(int(math.ceil(total / dt)) + 1) * dt
    pos = np.empty_like(t)
    vel = np.empty_like(t)
    acc = np.empty_like(t)
    p0 = v0 = a0 = 0.0
    starts = []
    for (length, jerk) in phases:
        starts.append((p0, v0, a0, jerk))
        p0 += v0 * length + a0 * length**2 / 2 + jerk * length**3 / 6
        v0 += a0 * length + jerk * length**2 / 2
        a0 += jerk * length
    index = np.clip(np.searchsorted(edges, t, side="right") - 1, 0, len(phases) - 1)
    for i, (ps, vs, as_, jerk) in enumerate(starts):
        m = index == i
        tau = t[m] - edges[i]
        pos[m] = ps + vs * tau + as_ * tau**2 / 2 + jerk * tau**3 / 6
        vel[m] = vs + as_ * tau + jerk * tau**2 / 2
        acc[m] = as_ + jerk * tau
    end = t >= total
    pos[end], vel[end], acc[end] = d, 0.0, 0.0
    return sign * pos, sign * vel, sign * acc
