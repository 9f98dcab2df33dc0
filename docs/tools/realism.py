"""What the rig effects of `driver.sim` do to the paper's results: writes docs/realism.md.

For the ideal plant, each effect alone and all together: the tracking limit (the largest single
step the paper's LQR follows without a fall or fault), the Table 2 integrals (x(0) =
[-pi/20, pi/40, 0, 0], 3 s, no reference) and the first step's undershoot on the paper's
Section 4.1 schedule. Every run is `run_simulation`, the daemon's own loop on the sim driver.
The effect sizes are set here once, before looking at the results; nothing is fitted.

    python docs/tools/realism.py          # about a minute; rewrites docs/realism.md
"""

from __future__ import annotations

import dataclasses
import math
import sys
from pathlib import Path
from typing import Any, Optional

ROOT = Path(__file__).resolve().parents[2]
TOOLS = Path(__file__).resolve().parent
for _p in (str(ROOT), str(TOOLS)):
    if _p not in sys.path:
        sys.path.insert(0, _p)

from experiments import md_table, provenance, with_limits, with_sim, with_steps  # noqa: E402
from hal.sim.config import AmplifierConfig, FrictionConfig  # noqa: E402
from rip_daemon.config import Config, load_config  # noqa: E402
from rip_daemon.run.simulate import run_simulation  # noqa: E402

OUT = ROOT / "docs" / "realism.md"
PAPER_LIMIT_RAD = 1.4
TABLE2_X0 = (-math.pi / 20, math.pi / 40, 0.0, 0.0)
STEP_AT_S, STEP_WINDOW_S = 0.5, 10.0


def alternating(plant, fraction: float):
    """Every parameter but gravity off by `fraction`, alternately up and down."""
    names = [f.name for f in dataclasses.fields(plant) if f.name != "gravity"]
    return dataclasses.replace(plant, **{n: getattr(plant, n) * (1 + fraction * (-1) ** i) for i, n in enumerate(names)})


def effects(plant) -> dict[str, dict[str, Any]]:
    """The effects and their sizes (chosen before the runs): the issue's reference rig for the
    arm friction and the deadband, a small pendulum bearing friction, one period of delay, 10 %
    model error."""
    each = {
        "arm Coulomb friction 0.003 N m": {"friction": FrictionConfig(arm_coulomb=0.003)},
        "pendulum Coulomb friction 0.0001 N m": {"friction": FrictionConfig(pendulum_coulomb=0.0001)},
        "amplifier deadband 0.65 V": {"amplifier": AmplifierConfig(deadband=0.65)},
        "measurement delay 1 period": {"delay_ticks": 1},
        "true plant +/-10 % (alternating)": {"plant": alternating(plant, 0.1)},
    }
    together = {"friction": FrictionConfig(arm_coulomb=0.003, pendulum_coulomb=0.0001),
                "amplifier": AmplifierConfig(deadband=0.65), "delay_ticks": 1, "plant": alternating(plant, 0.1)}
    return {"ideal plant": {}, **each, "all together": together}


def follows(config: Config, amplitude: float) -> bool:
    """Balanced through a single step of `amplitude` and the 10 s after it (no fall, no fault)."""
    cfg = with_limits(with_steps(config, [(STEP_AT_S, amplitude)]), arm_angle=100.0)
    res = run_simulation(cfg, duration=STEP_AT_S + STEP_WINDOW_S, initial_state=(0.0, 0.0, 0.0, 0.0))
    return not res["fell"] and res["fault"] is None


def settle_error(config: Config) -> Optional[float]:
    """The largest |alpha - r| over the last 2 s of the 10 s after a 1 rad step (None: it fell)."""
    cfg = with_limits(with_steps(config, [(STEP_AT_S, 1.0)]), arm_angle=100.0)
    res = run_simulation(cfg, duration=STEP_AT_S + STEP_WINDOW_S, initial_state=(0.0, 0.0, 0.0, 0.0),
                         telemetry_path=None)
    if res["fell"] or res["fault"]:
        return None
    return _late_error(cfg)


def _late_error(cfg: Config) -> float:
    from rip_daemon.run.clock import VirtualClock
    from rip_daemon.run.session import build_session, with_sim_driver

    worst = [0.0]

    class Probe:
        def poll(self, loop) -> None:
            if loop.t >= STEP_AT_S + STEP_WINDOW_S - 2.0:
                worst[0] = max(worst[0], abs(loop.driver.ground_truth()[0] - loop.r))

    session = build_session(with_sim_driver(cfg, (0.0, 0.0, 0.0, 0.0)), VirtualClock(), engage_at_once=True,
                            services=[Probe()])
    session.run(STEP_AT_S + STEP_WINDOW_S)
    return worst[0]


def tracking_limit(config: Config, hi: float = 6.0, resolution: float = 0.01) -> tuple[Optional[float], str]:
    """The largest amplitude followed below the first one that is not (bisection to `resolution`
    after a 0.2 rad grid up to `hi`), and a note on the whole grid (stick-slip makes falls erratic)."""
    grid = [round(0.2 * k, 6) for k in range(1, int(round(hi / 0.2)) + 1)]
    ok = [follows(config, a) for a in grid]
    if all(ok):
        return grid[-1], f"followed every step up to {hi:g} rad"
    first_bad = ok.index(False)
    note = f"{sum(ok)} of {len(grid)} grid steps followed"
    if any(ok[first_bad:]):
        note += f", the largest {max(a for a, g in zip(grid, ok) if g):.1f} rad"
    if first_bad == 0:
        return None, "fell on a 0.2 rad step; " + note
    lo, up = grid[first_bad - 1], grid[first_bad]
    while up - lo > resolution:
        mid = 0.5 * (lo + up)
        lo, up = (mid, up) if follows(config, mid) else (lo, mid)
    return lo, f"fails at {up:.2f} rad; " + note


def table2(config: Config) -> dict[str, float]:
    res = run_simulation(dataclasses.replace(config, reference=dataclasses.replace(config.reference, steps=())),
                         duration=3.0, initial_state=TABLE2_X0)
    return {**res["integrals"], "fell": res["fell"]}


def first_undershoot(config: Config) -> Optional[float]:
    res = run_simulation(config, duration=40.0)
    step = res["steps"][0]
    return None if res["fell"] else step["undershoot"]


def main() -> None:
    base = load_config(ROOT / "config" / "paper-sim.yaml")
    rows, results = [], {}
    for name, changes in effects(base.plant).items():
        cfg = with_sim(base, **changes) if changes else base
        limit, why = tracking_limit(cfg)
        t2 = table2(cfg)
        under = first_undershoot(cfg)
        late = settle_error(cfg)
        results[name] = (limit, why, t2, under)
        print(f"{name}: limit {limit} ({why})", file=sys.stderr)
        rows.append([name, "-" if limit is None else f"{limit:.2f}", why, "fell" if late is None else f"{late:.3f}",
                     f"{t2['x1_sq']:.4g}", f"{t2['x2_sq']:.4g}", f"{t2['u_abs']:.4g}", f"{t2['u_sq']:.4g}",
                     "fell" if under is None else f"{100 * under:.1f} %"])
    ideal = results["ideal plant"][0]
    alone = {n: r[0] for n, r in results.items() if n not in ("ideal plant", "all together")}
    together, together_note = results["all together"][0], results["all together"][1]
    low_alone = [n for n, v in alone.items() if v is None or v <= PAPER_LIMIT_RAD]
    verdict = [f"The ideal plant follows single steps up to {ideal:.2f} rad."]
    if low_alone:
        verdict.append("Alone, " + ", ".join(low_alone) + f" bring(s) the limit to {PAPER_LIMIT_RAD} rad or below.")
    else:
        known = [v for v in alone.values() if v is not None]
        verdict.append(f"Alone, no effect brings it to {PAPER_LIMIT_RAD} rad or below (they give "
                       f"{min(known):.2f}-{max(known):.2f} rad); friction and the deadband alone keep the arm "
                       "from settling instead (the arm-error column).")
    erratic = "the largest" in together_note  # some grid steps beyond the first failure were followed
    if erratic:
        verdict.append(f"All together the loop becomes erratic rather than limited: {together_note}. That is not "
                       f"a clean limit like the {PAPER_LIMIT_RAD} rad the paper reports, so at these sizes the "
                       "effects do not explain it as such; a measured rig (`identify`) would say which sizes "
                       "are real.")
    elif together is None:
        verdict.append(f"All together the loop does not follow even a 0.2 rad step ({together_note}).")
    else:
        verdict.append(f"All together the limit is {together:.2f} rad ({together_note}), "
                       + ("at or below" if together <= PAPER_LIMIT_RAD else "above") + f" the paper's {PAPER_LIMIT_RAD} rad.")
    lines = [
        "# What a real rig's imperfections do to the paper's results", "",
        "Generated by `python docs/tools/realism.py` (" + provenance() + "); do not edit by hand.", "",
        "The paper's controller (config/paper-sim.yaml: Q = diag(15, 1, 0.1, 0.1), R = 1, observer poles -22, -24, "
        "200 Hz, +/-10 V, 2048-count encoders) on the simulated plant, ideal and with the effects of "
        "`driver.sim.friction`, `amplifier`, `delay_ticks` and `plant` (docs/model.md). The sizes were set "
        "before the runs: the issue's reference rig (0.003 N m arm Coulomb friction, a 0.65 V deadband), a small "
        "pendulum bearing friction, one period of measurement delay, and every parameter 10 % off, alternately "
        "up and down. Nothing is fitted to the paper.", "",
        "- **Tracking limit**: the largest single step, from rest, that the loop balances through (no fall, no "
        f"fault in the {STEP_WINDOW_S:g} s after it), arm travel unlimited; to 0.01 rad. Whether the arm then "
        "settles is the next column: the largest true |alpha - r| over the last 2 s after a 1 rad step.",
        "- **Table 2**: the integrals over 3 s from x(0) = [-pi/20, pi/40, 0, 0] with no reference.",
        "- **Undershoot**: the first step (pi/4 at t = 0) of the Section 4.1 schedule, as a fraction of the step.", "",
        md_table(["plant", "tracking limit (rad)", "beyond it", "arm error 8-10 s after a 1 rad step (rad)", "int x1^2", "int x2^2", "int |u|", "int u^2",
                  "first step undershoot"], rows), "",
        "## Is the paper's hardware limit of 1.4 rad explained?", "",
        " ".join(verdict), "",
    ]
    OUT.write_text("\n".join(lines))
    print(OUT)


if __name__ == "__main__":
    main()
