"""`simulate`: the daemon's own loop on the simulated plant, paced by a virtual clock."""

from __future__ import annotations

import math
import time
from typing import Any, Optional, Sequence

from rip_daemon.config import Config
from rip_daemon.jsonable import plain
from rip_daemon.run.clock import VirtualClock
from rip_daemon.run.session import (ControllerFactory, PlantKind, build_session, default_duration,
                                    design_from_config, with_sim_driver)
from rip_daemon.errors import ConfigError


def run_simulation(config: Config, *, duration: Optional[float] = None, plant: Optional[PlantKind] = None,
                   initial_state: Optional[Sequence[float]] = None,
                   telemetry_path: Optional[str] = None,
                   controller_factory: Optional[ControllerFactory] = None) -> dict[str, Any]:
    """Run the loop in lockstep on the sim driver and return the `simulate --json` object.

    Balancing engages at once (no hold), as in the paper's simulations; the pendulum is free
    from t = 0. `plant` "linear" integrates the linearised plant (None: `driver.sim.dynamics`).
    Raises ConfigError/DesignError before anything runs. `controller_factory` runs another
    `Controller` in the same loop, for the experiments that compare velocity estimators.
    """
    given = initial_state is not None
    config = with_sim_driver(config, initial_state, plant)
    beta0 = config.driver.settings.initial_state[1]
    if config.controller.swing_up is None and abs(math.remainder(beta0, 2.0 * math.pi)) > config.limits.pendulum_angle:
        raise ConfigError("--initial-state" if given else "driver.sim.initial_state",
                          f"the pendulum starts at beta = {beta0:g} rad, beyond limits.pendulum_angle "
                          f"{config.limits.pendulum_angle:g}: balancing cannot start there")
    duration = default_duration(config) if duration is None else duration
    design = design_from_config(config)
    session = build_session(config, VirtualClock(), engage_at_once=True, telemetry_path=telemetry_path,
                            summary_window_end=duration, design=design, telemetry_label="--telemetry",
                            controller_factory=controller_factory)
    loop = session.loop
    started = time.perf_counter()
    session.run(duration)
    wall = time.perf_counter() - started
    sup = loop.supervisor
    sim = config.driver.settings
    result: dict[str, Any] = {
        "ticks": loop.ticks,
        "duration_s": duration,
        "wall_s": wall,
        "realtime_factor": duration / wall if wall > 0 else None,
        "plant": sim.dynamics,
        "rate_hz": config.loop.rate_hz,
        "initial_state": list(sim.initial_state),
        "fell": sup.falls > 0 or loop.summary.passed_fall_angle,
        "fault": sup.first_fault,
        "fault_kind": sup.first.kind.key if sup.first is not None else None,
        "final_state": sup.state,
        "final_u_confirmed": loop.final_u_confirmed,
        "state_before_stop": loop.state_before_stop,
        "fault_latched": sup.latched,
        "latched_fault": sup.fault_reason if sup.latched else None,
        "swing_up": config.controller.swing_up is not None,
        "swing_up_s": sup.first_catch_t,
        "catches": sup.catches,
        "falls": sup.falls,
        "stuck_arm_probes": sup.stuck_arm_probes,
    }
    result.update(loop.summary.as_dict())
    result["telemetry"] = telemetry_path
    result["telemetry_rows"] = loop.telemetry.rows if loop.telemetry is not None else None
    return plain(result)


def _fell_text(result: dict[str, Any]) -> str:
    if not result["fell"]:
        return "no"
    first = result["fault"] if result["fault_kind"] == "fall" else None
    return f"yes, {result['falls']} time(s)" + (f" (first: {first})" if first else "")


def simulation_text(result: dict[str, Any]) -> str:
    """A few lines for a person reading the terminal."""
    lines = [
        f"simulated {result['duration_s']:g} s ({result['ticks']} ticks, {result['plant']} plant) "
        f"in {result['wall_s']:.2f} s: {result['realtime_factor']:.0f}x real time",
        f"ended {result['state_before_stop']}; fell: {_fell_text(result)}; latched fault: "
        f"{result['latched_fault'] or 'none'}",
        f"max |beta| while balancing {result['max_abs_beta']:.3f} rad; max |u| {result['max_abs_u']:.2f} V; "
        f"saturated {100 * result['saturated_fraction']:.2f} % of the balancing ticks",
    ]
    if result.get("swing_up"):
        lines.append(f"swing-up: caught after {result['swing_up_s']:.2f} s; {result['catches']} catch(es), "
                     f"{result['falls']} fall(s)" if result["swing_up_s"] is not None else
                     f"swing-up: never caught in the {result['duration_s']:g} s simulated")
    i = result["integrals"]
    lines.append(f"integrals: (alpha-r)^2 {i['x1_sq']:.4g}, beta^2 {i['x2_sq']:.4g}, |u| {i['u_abs']:.4g}, u^2 {i['u_sq']:.4g}")
    for s in result["steps"]:
        if not s["reached"]:
            lines.append(f"step at {s['at']:g} s: not reached")
            continue
        settle = f"{s['settling_s']:.2f} s" if s["settling_s"] is not None else "not settled"
        lines.append(f"step at {s['at']:g} s by {s['amplitude']:+.4f} rad: undershoot {100 * s['undershoot']:.2f} %, "
                     f"overshoot {100 * s['overshoot']:.2f} %, settled within {result['settle_band_rad']:g} rad: {settle}")
    if result.get("telemetry"):
        lines.append(f"telemetry: {result['telemetry']} ({result['telemetry_rows']} rows)")
    return "\n".join(lines)
