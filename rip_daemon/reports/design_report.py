"""`design`: the design as a JSON object (`design --json`) and as a short text."""

from __future__ import annotations

from typing import Any

import numpy as np

from rip_daemon.config import Config
from rip_daemon.control.design import Design
from rip_daemon.control.swing_up_reach import Reach, bang_bang_reach
from rip_daemon.jsonable import plain


def _poles(values: np.ndarray) -> list[list[float]]:
    ordered = sorted(np.asarray(values, dtype=complex).tolist(), key=lambda z: (z.real, z.imag))
    return [[z.real, z.imag] for z in ordered]


def design_dict(d: Design) -> dict[str, Any]:
    """Everything `design --json` reports (the fields docs/design.md lists first)."""
    return {
        "A": plain(d.A), "B": plain(d.B), "C": plain(d.C),
        "K": plain(d.K.ravel()), "L": plain(d.L),
        "observer_poles": _poles(d.observer_poles),
        "closed_loop_poles": _poles(d.closed_loop_poles),
        "controllable": d.controllable, "observable": d.observable,
        "K_source": d.K_source, "L_source": d.L_source,
        "K_i": d.K_i,  # u -= K_i * integral of (alpha - r); 0 without controller.integral
        "observer_matrices": {"A_hat": plain(d.A_hat), "B_hat": plain(d.B_hat), "F_hat": plain(d.F_hat)},
        "discrete": {
            "period_s": d.period_s,
            "method": d.discretisation,
            "method_description": ("reduced-order observer of the ZOH-sampled plant, poles at exp(lambda T)"
                                   if d.discretisation == "exact" else
                                   "continuous observer with y and u held over the period (matrix exponential)"),
            "L_d": plain(d.L_d),
            "Phi": plain(d.Phi), "Gamma_y": plain(d.Gamma_y), "Gamma_u": plain(d.Gamma_u),
            "Ad": plain(d.Ad), "Bd": plain(d.Bd),
            "closed_loop_poles": _poles(d.discrete_closed_loop_poles),
            "closed_loop_pole_max_abs": float(np.max(np.abs(d.discrete_closed_loop_poles))),
        },
        # with controller.compensation.disturbance_pole: the observer of (alpha_dot, beta_dot, d)
        "disturbance_observer": None if d.disturbance is None else {
            "L_d": plain(d.disturbance.L_d), "Phi": plain(d.disturbance.Phi),
            "Gamma_y": plain(d.disturbance.Gamma_y), "Gamma_u": plain(d.disturbance.Gamma_u.ravel()),
            "poles_z": _poles(d.disturbance.poles),
            "poles_continuous": _poles(d.disturbance.continuous_poles(d.period_s)),
        },
        # with controller.input_delay_s > 0: u -= K_past . (u[k-m] ... u[k-1]); the observer's
        # input term is Gamma_now u[k-n] + Gamma_before u[k-n-1] (Gamma_u above is Gamma_now)
        "input_delay": None if d.delay is None else {
            "seconds": d.delay.seconds, "whole_periods": d.delay.whole, "fraction_s": d.delay.fraction_s,
            "K_past": plain(d.delay.K_past), "Gamma_now": plain(d.delay.Gamma_now.ravel()),
            "Gamma_before": plain(d.delay.Gamma_before.ravel()),
            "B_now": plain(d.delay.B_now.ravel()), "B_before": plain(d.delay.B_before.ravel()),
        },
    }


def design_text(d: Design) -> str:
    """A short human-readable design report."""
    def row(v: np.ndarray) -> str:
        return "[" + ", ".join(f"{x:.4f}" for x in np.ravel(v)) + "]"

    def poles(v: np.ndarray) -> str:
        return ", ".join(f"{z[0]:.3f}{z[1]:+.3f}j" if abs(z[1]) > 1e-9 else f"{z[0]:.3f}" for z in _poles(v))

    lines = [
        f"A = {row(d.A[2])} (row 3), {row(d.A[3])} (row 4)",
        f"B = {row(d.B)}",
        f"K = {row(d.K)}   ({'LQR' if d.K_source == 'lqr' else 'given'})"
        + (f", K_i = {d.K_i:.4f} on the integral of (alpha - r)" if d.K_i else ""),
        f"L = {row(d.L[0])}, {row(d.L[1])}   ({'pole placement' if d.L_source == 'poles' else 'given'})",
        f"observer poles = {poles(d.observer_poles)}",
        f"closed-loop poles (continuous{', without the integrator' if d.K_i else ''}) = {poles(d.closed_loop_poles)}",
        f"controllable = {d.controllable}, observable = {d.observable}",
        f"discrete observer ({d.discretisation}, T = {d.period_s:g} s): eta+ = Phi eta + Gamma_y y + Gamma_u u, "
        f"x_b = eta + L_d y",
        f"  L_d = {row(d.L_d[0])}, {row(d.L_d[1])}",
        f"  Phi = {row(d.Phi[0])}, {row(d.Phi[1])}",
        f"  Gamma_y = {row(d.Gamma_y[0])}, {row(d.Gamma_y[1])}",
        f"  Gamma_u = {row(d.Gamma_u)}",
        f"sampled closed loop at {1.0 / d.period_s:g} Hz: max |z| = {np.max(np.abs(d.discrete_closed_loop_poles)):.4f} (stable)",
    ]
    if d.disturbance is not None:
        dob = d.disturbance
        lines[-1:-1] = [
            "disturbance observer (controller.compensation.disturbance_pole): (alpha_dot, beta_dot, d) = eta + L_d y,",
            f"  d the voltage disturbance at the plant input, poles {poles(dob.continuous_poles(d.period_s))} (1/s); "
            "the law subtracts d",
            f"  L_d = {row(dob.L_d[0])}, {row(dob.L_d[1])}, {row(dob.L_d[2])}",
        ]
    if d.delay is not None:
        dl = d.delay
        lines[-1:-1] = [
            f"input delay (controller.input_delay_s) {dl.seconds:g} s = {dl.whole} periods + {dl.fraction_s:g} s: "
            f"the LQR of the delayed plant, u -= K_past (u[k-{dl.past}] ... u[k-1])",
            f"  K_past = {row(dl.K_past)}, Gamma_now = {row(dl.Gamma_now)} (u[k-{dl.whole}]), "
            f"Gamma_before = {row(dl.Gamma_before)} (u[k-{dl.whole + 1}])",
        ]
    return "\n".join(lines)


def swing_up_reach(config: Config) -> Reach | None:
    """How far bang-bang pumping at limits.voltage gets on the configured plant (None: no swing-up)."""
    if config.controller.swing_up is None:
        return None
    return bang_bang_reach(config.plant, config.limits.voltage, config.period_s)


def reach_warning(reach: Reach, config: Config, key: str = "plant") -> str:
    """The sentence that says the upright energy is out of reach, and why."""
    plant = config.plant if key == "plant" else config.driver.sections["sim"].plant
    return (f"swing-up cannot reach the upright: even bang-bang pumping at +/-{reach.voltage:g} V gets only "
            f"{100 * reach.fraction:.0f} % of the upright energy in {reach.horizon_s:g} s with "
            f"{key}.pendulum_damping {plant.pendulum_damping:g} N m s/rad")


def reach_warnings(config: Config) -> list[str]:
    """The reach warnings for the design's plant and, when it differs, the simulated rig's."""
    if config.controller.swing_up is None:
        return []
    out = []
    reach = swing_up_reach(config)
    if reach is not None and not reach.reachable:
        out.append(reach_warning(reach, config))
    sim = config.driver.sections.get("sim")
    if sim is not None and sim.plant is not None and sim.plant != config.plant:
        truth = bang_bang_reach(sim.plant, config.limits.voltage, config.period_s)
        if not truth.reachable:
            out.append(reach_warning(truth, config, "driver.sim.plant"))
    return out


def law_dict(config: Config) -> dict[str, Any]:
    """What the loop runs beside the design: compensation and swing-up, as configured."""
    comp, swing = config.controller.compensation, config.controller.swing_up
    out: dict[str, Any] = {
        "compensation": None if comp is None else {"deadband": comp.deadband, "coulomb": comp.coulomb,
                                                   "band": comp.band, "disturbance_pole": comp.disturbance_pole,
                                                   "adapt_rate": comp.adapt_rate, "rest_threshold": comp.rest_threshold},
        "swing_up": None,
    }
    if swing is not None:
        reach = swing_up_reach(config)
        out["swing_up"] = {**plain(swing.__dict__), "bang_bang_reach": {
            "fraction": reach.fraction, "reached_upright_s": reach.reached_upright_s,
            "voltage": reach.voltage, "horizon_s": reach.horizon_s}}
    return out


def law_text(config: Config) -> str:
    """`law_dict` for a person: a line each for compensation and swing-up (empty without them)."""
    comp, swing = config.controller.compensation, config.controller.swing_up
    lines = []
    if comp is not None:
        learnt = (f"; learnt online at {comp.adapt_rate:g} 1/s" if comp.adapt_rate is not None else "")
        rest = (f"; a stuck arm left alone below {comp.rest_threshold:g} V" if comp.rest_threshold > 0 else "")
        lines.append(f"compensation: deadband {comp.deadband:g} V, Coulomb {comp.coulomb:g} V "
                     f"(at rest below {comp.band:g} rad/s: in the direction of the push){learnt}{rest}")
    if swing is not None:
        reach = swing_up_reach(config)
        lines.append(f"swing-up: energy gain {swing.energy_gain:g} (m/s^2)/unit, at most {swing.max_acceleration:g} m/s^2 "
                     f"at the arm tip, catch inside {swing.catch_angle:g} rad, on a fall: {swing.on_fall}")
        lines.append(f"  the upright energy is within reach: bang-bang at +/-{reach.voltage:g} V, the most any law "
                     f"can pump, gets there after {reach.reached_upright_s:.2f} s (the pump, limited to "
                     f"{swing.max_acceleration:g} m/s^2, takes longer)"
                     if reach.reachable else "  warning: " + reach_warning(reach, config))
    return "\n".join(lines)
