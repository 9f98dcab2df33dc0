"""`plot`: a run's telemetry drawn in the style of the paper's Figs. 6-11 (needs matplotlib)."""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Optional

from rip_daemon.errors import UsageError


def read_telemetry(path: str | Path) -> dict[str, list]:
    """Columns of a telemetry CSV as lists (floats, and text for `state`)."""
    with open(path, newline="", encoding="ascii") as f:
        reader = csv.DictReader(f)
        cols: dict[str, list] = {name: [] for name in reader.fieldnames or []}
        for row in reader:
            for name, value in row.items():
                if name in ("state", "fault"):
                    cols[name].append(value)
                else:
                    cols[name].append(float(value) if value not in ("", None) else math.nan)
    return cols


def plot_run(csv_path: str, output: Optional[str] = None) -> str:
    """Draw angles with the reference, velocities with their estimates, and the voltage."""
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise UsageError("plot needs matplotlib: pip install 'rip-daemon[plot]'") from None
    try:
        data = read_telemetry(csv_path)
    except (OSError, ValueError, KeyError) as exc:
        raise UsageError(f"cannot read telemetry {csv_path}: {exc}") from None
    out = output or str(Path(csv_path).with_suffix(".png"))
    t = data["t"]
    truth = any(not math.isnan(v) for v in data.get("alpha_dot_true", []))
    fig, axes = plt.subplots(4, 1, figsize=(9, 10), sharex=True)
    ax = axes[0]
    ax.plot(t, data["r"], "k--", lw=1, label="r (reference)")
    ax.plot(t, data["alpha"], lw=1.2, label="alpha (arm)")
    ax.set_ylabel("arm angle (rad)")
    ax.legend(loc="best")
    ax = axes[1]
    ax.plot(t, data["beta"], lw=1.2, color="tab:red", label="beta (pendulum)")
    ax.set_ylabel("pendulum angle (rad)")
    ax.legend(loc="best")
    ax = axes[2]
    if truth:
        ax.plot(t, data["alpha_dot_true"], lw=1, color="tab:blue", label="alpha_dot (true)")
        ax.plot(t, data["beta_dot_true"], lw=1, color="tab:red", label="beta_dot (true)")
    ax.plot(t, data["alpha_dot_hat"], "--", lw=1, color="tab:cyan", label="alpha_dot (observer)")
    ax.plot(t, data["beta_dot_hat"], "--", lw=1, color="tab:orange", label="beta_dot (observer)")
    ax.set_ylabel("angular velocity (rad/s)")
    ax.legend(loc="best", fontsize=8)
    ax = axes[3]
    ax.plot(t, data["u"], lw=1, color="tab:green", label="u (motor voltage)")
    ax.set_ylabel("voltage (V)")
    ax.set_xlabel("t (s)")
    ax.legend(loc="best")
    for a in axes:
        a.grid(True, alpha=0.3)
    fig.suptitle(Path(csv_path).name)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
