"""The sweep's summary (`robustness --json`), its text for a terminal, and its PNG map."""

from __future__ import annotations

from typing import Any, Optional

import numpy as np

from rip_daemon.reports.plot import pyplot
from rip_daemon.robustness.sampling import VARIED, percentiles, score


def influence(samples: list[dict[str, Any]]) -> list[tuple[str, float]]:
    """Parameters ranked by |rank correlation| of their deviation with how bad the run was."""
    scores = [score(s) for s in samples]
    ranks = _ranks([failed * 1e12 + min(x1, 1e12) for failed, x1 in scores])
    out = []
    for name in VARIED:
        dev = _ranks([s["deviation"][name] for s in samples])
        corr = float(np.corrcoef(dev, ranks)[0, 1]) if np.std(dev) > 0 and np.std(ranks) > 0 else 0.0
        out.append((name, abs(corr) if np.isfinite(corr) else 0.0))
    return sorted(out, key=lambda kv: -kv[1])


def summarise(samples: list[dict[str, Any]], margins: dict[str, Any], *, spread: float, duration: float,
              seed: int, wall_s: float, workers: int, runner: str) -> dict[str, Any]:
    balanced = [s for s in samples if s["balanced"]]
    worst = max(samples, key=score)
    integrals = {k: percentiles([s["integrals"][k] for s in balanced]) for k in ("x1_sq", "x2_sq", "u_abs", "u_sq")}
    steps = max((len(s["undershoots"]) for s in balanced), default=0)
    undershoot = [percentiles([s["undershoots"][i] for s in balanced if len(s["undershoots"]) > i])
                  for i in range(steps)]
    return {
        "samples": len(samples), "balanced": len(balanced),
        "balanced_fraction": len(balanced) / len(samples) if samples else None,
        "spread": spread, "duration_s": duration, "seed": seed,
        "worst": {"index": worst["index"], "balanced": worst["balanced"], "fault": worst["fault"],
                  "deviation": worst["deviation"], "arm_coulomb": worst["arm_coulomb"],
                  "deadband": worst["deadband"], "beta0": worst["beta0"], "x1_sq": worst["integrals"]["x1_sq"]},
        "integrals": integrals, "undershoot": undershoot,
        "influence": [{"parameter": n, "abs_rank_correlation": c} for n, c in influence(samples)],
        "margins": margins, "wall_s": wall_s, "workers": workers, "runner": runner,
    }


def summary_text(s: dict[str, Any]) -> str:
    m = s["margins"]
    lines = [f"{s['balanced']} of {s['samples']} samples balanced ({100 * s['balanced_fraction']:.1f} %), "
             f"parameters within +/-{100 * s['spread']:g} %, {s['duration_s']:g} s each, "
             f"{s['wall_s']:.1f} s " + (f"on {s['workers']} worker(s) ({s['runner']})" if s["workers"] else f"on {s['runner']}")]
    x1 = s["integrals"]["x1_sq"]
    if x1:
        lines.append(f"(alpha-r)^2 integral: median {x1['p50']:.4g}, 95th percentile {x1['p95']:.4g}, max {x1['max']:.4g}")
    w = s["worst"]
    devs = ", ".join(f"{k} {100 * v:+.0f} %" for k, v in sorted(w["deviation"].items(), key=lambda kv: -abs(kv[1]))[:3])
    lines.append(f"worst: sample {w['index']} ({'balanced' if w['balanced'] else w['fault'] or 'fell'}); {devs}; "
                 f"arm Coulomb {w['arm_coulomb']:.4f} N m, deadband {w['deadband']:.2f} V")
    top = ", ".join(f"{d['parameter']} ({d['abs_rank_correlation']:.2f})" for d in s["influence"][:2])
    lines.append(f"most influential: {top}")
    lines.append(f"nominal margins at the plant input: gain x{_g(m['gain_margin_lower'])} to x{_g(m['gain_margin_upper'])}, "
                 f"phase {_g(m['phase_margin_deg'], '.1f')} deg at {_g(m['crossover_rad_s'], '.1f')} rad/s, "
                 f"delay {_g(m['delay_margin_s'] and 1e3 * m['delay_margin_s'], '.1f')} ms "
                 f"({_g(m['delay_margin_periods'], '.1f')} periods)")
    return "\n".join(lines)


def draw_map(samples: list[dict[str, Any]], summary: dict[str, Any], path: str) -> None:
    """Success and the (alpha-r)^2 integral over the two most influential parameters."""
    plt = pyplot("-o")

    first, second = (d["parameter"] for d in summary["influence"][:2])
    fig, ax = plt.subplots(figsize=(7, 5.5))
    ok = [s for s in samples if s["balanced"]]
    bad = [s for s in samples if not s["balanced"]]
    if ok:
        points = ax.scatter([100 * s["deviation"][first] for s in ok], [100 * s["deviation"][second] for s in ok],
                            c=[s["integrals"]["x1_sq"] for s in ok], cmap="viridis", s=14)
        fig.colorbar(points, ax=ax, label="integral of (alpha - r)^2 (rad^2 s)")
    if bad:
        ax.scatter([100 * s["deviation"][first] for s in bad], [100 * s["deviation"][second] for s in bad],
                   marker="x", color="red", s=30, label=f"did not balance ({len(bad)})")
        ax.legend(loc="upper right")
    ax.set_xlabel(f"{first}: deviation from the design (%)")
    ax.set_ylabel(f"{second}: deviation from the design (%)")
    ax.set_title(f"{summary['balanced']} of {summary['samples']} balanced, +/-{100 * summary['spread']:g} % spread")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _ranks(values: list[float]) -> np.ndarray:
    return np.argsort(np.argsort(np.asarray(values, dtype=float))).astype(float)


def _g(value: Optional[float], fmt: str = ".3g") -> str:
    return "-" if value is None else format(value, fmt)
