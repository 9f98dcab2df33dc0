"""Commissioning step 3: the controller and reference blocks designed from the identified rig.

The user's LQR weights and observer poles are kept when given, else the paper's (stated in the
output). The compensation comes from the identified deadband and Coulomb friction, with the shipped
frictional law's learning and rest threshold unless the input sets them; the swing-up's
arm-tip acceleration from what the voltage limit gives the identified motor; the shaping's
acceleration from the lean a constant arm acceleration causes (beta = L1 alpha'' / g for the
linearised pendulum), so a move leans the pendulum by a stated bound whatever the rig. The
delay identify measured from a write to its effect on the readings becomes
`controller.input_delay_s`, so the LQR and the observer are designed for the loop that runs.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from typing import Any, Callable, Optional

from furuta import FurutaDynamics, FurutaParameters

DEFAULT_Q = [15.0, 1.0, 0.1, 0.1]   # the paper's weights (config/paper-sim.yaml)
DEFAULT_R = 1.0
DEFAULT_POLES = [-22.0, -24.0]      # the paper's observer poles, 1/s
# The compensation: config/friction-sim.yaml's law, the one benchmarks/friction_compensation.py
# found to hold best on rigs whose friction its config does not describe: the identified
# amplitudes fed forward, the disturbance the observer sees left, the two amplitudes learnt online
# from it, and a stuck arm left alone below REST_THRESHOLD (the input's own values when it gives
# them). It replaced integral action (weight 10) beside the feedforward (docs/design.md gives the
# commission benchmark's figures with each).
DISTURBANCE_POLE = -60.0            # 1/s
ADAPT_RATE = 3.0                    # 1/s
REST_THRESHOLD = 0.4                # V
# The share of the arm-tip acceleration the voltage limit gives from rest that the swing-up may
# ask for when the input config sets none: the rest is headroom for the pull back to the start
# and the compensation (back-EMF costs little at pumping speeds: about 7 % on Table 1's rig).
SWING_ACCELERATION_SHARE = 0.35
SHAPING_LEAN_RAD = 0.085            # the steady lean a shaped move's acceleration may cause
SHAPING_VELOCITY = 7.0              # rad/s, as the shipped shaping
SHAPING_JERK = 200.0                # rad/s^3
# A delay identified below this share of a period is designed as none (the paper's design): the
# fit resolves the delay to a few hundredths of a period, and so little changes nothing measurable.
MIN_DESIGNED_DELAY_PERIODS = 0.1


@dataclass(frozen=True)
class Retune:
    """One stated step towards a more conservative design."""

    what: str
    apply: Callable[[dict[str, Any]], None]


def controller_block(base: dict[str, Any], identified: dict[str, Any], plant: FurutaParameters,
                     voltage_limit: float, swing_up: bool) -> tuple[dict[str, Any], list[str]]:
    """The new `controller:` block and the defaults it stated (the user's weights kept)."""
    given = base.get("controller") or {}
    stated: list[str] = []
    lqr = copy.deepcopy(given.get("lqr"))
    if lqr is None:
        lqr = {"Q": list(DEFAULT_Q), "R": DEFAULT_R}
        stated.append(f"controller.lqr: the paper's Q {DEFAULT_Q} and R {DEFAULT_R:g} (the input gave none)")
    poles = (given.get("observer") or {}).get("poles")
    if poles is None:
        poles = list(DEFAULT_POLES)
        stated.append(f"controller.observer.poles: the paper's {DEFAULT_POLES} (the input gave none)")
    block: dict[str, Any] = {"lqr": lqr, "observer": {"poles": list(poles)}}
    comp = identified["compensation"]
    if comp["deadband"] > 0 or comp["coulomb"] > 0:
        block["compensation"] = {"deadband": round(float(comp["deadband"]), 4), "coulomb": round(float(comp["coulomb"]), 4),
                                 **_compensation_settings(given.get("compensation") or {}, stated)}
    elif given.get("compensation") is not None:
        stated.append("controller.compensation: none (identify found neither a deadband nor Coulomb friction; "
                      "the input's block is not carried over)")
    if given.get("integral") is not None:
        block["integral"] = copy.deepcopy(given["integral"])
    if swing_up:
        swing = dict(given.get("swing_up") or {})
        if "max_acceleration" not in swing:
            swing["max_acceleration"] = round(swing_acceleration(plant, voltage_limit), 3)
            stated.append(f"controller.swing_up.max_acceleration: {SWING_ACCELERATION_SHARE:g} of the "
                          f"{swing_acceleration(plant, voltage_limit) / SWING_ACCELERATION_SHARE:.3g} m/s^2 the "
                          "voltage limit gives the identified arm from rest")
        swing.setdefault("on_fall", "swing_up")
        block["swing_up"] = swing
    return block, stated


def _compensation_settings(given: dict[str, Any], stated: list[str]) -> dict[str, Any]:
    """The compensation's settings beside the identified amplitudes: the input's where it gives
    them, else the shipped frictional law's (each default stated)."""
    out: dict[str, Any] = {}
    for key, default, what in (("disturbance_pole", DISTURBANCE_POLE, "1/s"), ("adapt_rate", ADAPT_RATE, "1/s"),
                               ("rest_threshold", REST_THRESHOLD, "V")):
        if key in given:  # the input's, an explicit null (e.g. no learning) included
            out[key] = given[key]
        elif key == "adapt_rate" and out["disturbance_pole"] is None:  # learning needs the disturbance observer
            out[key] = None
            stated.append("controller.compensation.adapt_rate: none (the input turned the disturbance observer "
                          "off, which learning needs)")
        else:
            out[key] = default
            stated.append(f"controller.compensation.{key}: {default:g} {what}, config/friction-sim.yaml's (the input gave none)")
    if given.get("band") is not None:  # the input's "at rest" band, as given
        out["band"] = given["band"]
    return out


def swing_acceleration(plant: FurutaParameters, voltage_limit: float) -> float:
    """m/s^2 at the arm tip the swing-up may ask for: a share of what the limit gives from rest."""
    alpha_ddot = FurutaDynamics(plant).derivative((0.0, math.pi, 0.0, 0.0), voltage_limit)[2]
    return SWING_ACCELERATION_SHARE * abs(alpha_ddot) * plant.arm_length


def shaping_block(base: dict[str, Any], plant: FurutaParameters) -> dict[str, Any]:
    """The `reference.shaping:` block: an S-curve whose acceleration leans the pendulum by at most
    SHAPING_LEAN_RAD in steady state."""
    accel = SHAPING_LEAN_RAD * plant.gravity / plant.arm_length
    given = ((base.get("reference") or {}).get("shaping") or {})
    return {"kind": given.get("kind", "s_curve") if given.get("kind", "s_curve") != "none" else "s_curve",
            "max_velocity": given.get("max_velocity", SHAPING_VELOCITY),
            "max_acceleration": round(accel, 3), "max_jerk": given.get("max_jerk", SHAPING_JERK)}


def retune_steps() -> list[Retune]:
    """The steps tried, in order and cumulatively, when too few sampled rigs pass."""

    def slower_observer(c: dict[str, Any]) -> None:
        c["controller"]["observer"]["poles"] = [round(0.75 * p, 3) for p in c["controller"]["observer"]["poles"]]

    def gentler_lqr(c: dict[str, Any]) -> None:
        lqr = c["controller"]["lqr"]
        lqr["R"] = round(2.0 * float(lqr["R"]), 6)

    def gentler_swing(c: dict[str, Any]) -> None:
        swing = c["controller"].get("swing_up")
        if swing is not None:
            swing["max_acceleration"] = round(0.8 * swing["max_acceleration"], 3)

    def gentler_shaping(c: dict[str, Any]) -> None:
        shaping = c["reference"]["shaping"]
        shaping["max_acceleration"] = round(0.7 * shaping["max_acceleration"], 3)

    return [Retune("observer poles 25 % slower", slower_observer),
            Retune("LQR's R doubled (less voltage per unit of error)", gentler_lqr),
            Retune("swing-up acceleration 20 % lower", gentler_swing),
            Retune("shaping acceleration 30 % lower", gentler_shaping)]


def tuned_data(base: dict[str, Any], identified: dict[str, Any], voltage_limit: float, period_s: float, swing_up: bool,
               steps: Optional[list[dict[str, float]]] = None) -> tuple[dict[str, Any], list[str]]:
    """The whole tuned config as data: the input's driver, limits, loop, telemetry and control,
    the identified `plant:`, the new controller and reference shaping."""
    plant = FurutaParameters(**identified["plant"])
    data = copy.deepcopy(base)
    data["plant"] = {k: float(v) for k, v in identified["plant"].items()}
    data["controller"], stated = controller_block(base, identified, plant, voltage_limit, swing_up)
    delay_s = round(float(identified.get("delay_ticks") or 0.0) * period_s, 6)
    if delay_s >= MIN_DESIGNED_DELAY_PERIODS * period_s and "input_delay_s" not in (base.get("controller") or {}):
        data["controller"]["input_delay_s"] = delay_s
        stated.append(f"controller.input_delay_s: {delay_s * 1e3:.2f} ms, the delay identify measured from a write "
                      f"to its effect on the readings ({identified['delay_ticks']:.2f} periods)")
    elif "input_delay_s" in (base.get("controller") or {}):
        data["controller"]["input_delay_s"] = base["controller"]["input_delay_s"]
    reference = dict(data.get("reference") or {})
    reference["shaping"] = shaping_block(base, plant)
    if steps is not None:
        reference["steps"] = steps
    data["reference"] = reference
    return data, stated
