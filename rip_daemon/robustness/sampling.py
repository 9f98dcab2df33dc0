"""One Monte Carlo sample: a true plant drawn around the design's, run through the `simulate`
path (the daemon's own loop on the sim driver), reduced to what the sweep reports.

Each sample draws from its own generator, seeded by (seed, index), so a sample's plant and its
result do not depend on which worker ran it, or in which order.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Optional

import numpy as np

from furuta import FurutaParameters
from rip_daemon.config import Config
from rip_daemon.run.session import with_sim_driver
from rip_daemon.run.simulate import run_simulation

# Every plant parameter but gravity is uncertain on a real rig.
VARIED = tuple(f.name for f in dataclasses.fields(FurutaParameters) if f.name != "gravity")
INITIAL_BETA_RAD = 0.05  # the pendulum starts anywhere within this of upright, at rest


@dataclass(frozen=True)
class SweepSpec:
    """What every sample shares: the config, the spread and the run length."""

    config: Config
    spread: float     # each parameter within +/- spread (a fraction) of the design's
    duration: float   # s of closed loop per sample
    seed: int


def draw(spec: SweepSpec, index: int) -> dict[str, Any]:
    """The true rig of sample `index`: relative parameter deviations, dry friction and deadband
    up to the config's `driver.sim` values (none there: none drawn), the initial angle."""
    rng = np.random.default_rng([spec.seed, index])
    deviation = {name: float(rng.uniform(-spec.spread, spec.spread)) for name in VARIED}
    sim = with_sim_driver(spec.config).driver.settings
    most_coulomb = sim.friction.arm_coulomb if sim.friction is not None else 0.0
    most_deadband = sim.amplifier.deadband if sim.amplifier is not None else 0.0
    coulomb = float(rng.uniform(0.0, most_coulomb)) if most_coulomb else 0.0
    deadband = float(rng.uniform(0.0, most_deadband)) if most_deadband else 0.0
    beta0 = float(rng.uniform(-INITIAL_BETA_RAD, INITIAL_BETA_RAD))
    return {"deviation": deviation, "arm_coulomb": coulomb, "deadband": deadband, "beta0": beta0}


def sample_config(spec: SweepSpec, drawn: dict[str, Any]) -> Config:
    """The config whose `driver.sim` is the drawn rig (the controller still designed from `plant:`)."""
    nominal = spec.config.plant
    truth = dataclasses.replace(nominal, **{k: getattr(nominal, k) * (1.0 + d) for k, d in drawn["deviation"].items()})
    config = with_sim_driver(spec.config, initial_state=(0.0, drawn["beta0"], 0.0, 0.0))
    sim = config.driver.settings  # friction and deadband only where the config has them (their upper bounds)
    friction = sim.friction and dataclasses.replace(sim.friction, arm_coulomb=drawn["arm_coulomb"], arm_stiction=None)
    amplifier = sim.amplifier and dataclasses.replace(sim.amplifier, deadband=drawn["deadband"])
    sim = dataclasses.replace(sim, plant=truth, friction=friction, amplifier=amplifier, faults=(), realtime=False)
    return dataclasses.replace(config, driver=dataclasses.replace(config.driver, sections={"sim": sim}))


def run_sample(spec: SweepSpec, index: int) -> dict[str, Any]:
    """Draw sample `index`, run it, and keep what the report needs (a plain, picklable dict)."""
    drawn = draw(spec, index)
    result = run_simulation(sample_config(spec, drawn), duration=spec.duration)
    undershoots = [s["undershoot"] for s in result["steps"] if s["undershoot"] is not None]
    return {
        "index": index,
        **drawn,
        "balanced": not result["fell"] and result["fault"] is None,
        "fault": result["fault"],
        "max_abs_beta": result["max_abs_beta"],
        "integrals": result["integrals"],
        "undershoots": undershoots,
    }


def score(sample: dict[str, Any]) -> tuple[int, float]:
    """How bad a sample is: any that did not balance is worse than every one that did; then by
    the integral of (alpha - r)^2."""
    x1 = sample["integrals"]["x1_sq"]
    return (0 if sample["balanced"] else 1, x1 if x1 is not None and math.isfinite(x1) else math.inf)


def percentiles(values: list[float]) -> Optional[dict[str, float]]:
    if not values:
        return None
    arr = np.asarray(values, dtype=float)
    return {"p5": float(np.percentile(arr, 5)), "p50": float(np.percentile(arr, 50)),
            "p95": float(np.percentile(arr, 95)), "max": float(arr.max())}
