"""`plot`: a run's telemetry drawn in the style of the paper's Figs. 6-11 (needs matplotlib)."""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any, Optional

from hal.errors import first_line
from rip_daemon.errors import UsageError


# What `plot` draws; the truth columns are optional (empty except on the sim).
NEEDED = ("t", "r", "alpha", "beta", "alpha_dot_hat", "beta_dot_hat", "u")
_TEXT = ("state", "fault")


def read_telemetry(path: str | Path) -> dict[str, list]:
    """Columns of a telemetry CSV as lists (floats, and text for `state` and `fault`).

    Raises UsageError, in one line naming the file (and the line and column where it applies),
    for an unreadable, empty, foreign or malformed file; OSError passes through.
    """
    name = str(path)
    with open(path, newline="", encoding="ascii", errors="strict") as f:
        try:
            reader = csv.reader(_whole_lines(f))
            header = next(reader, None)
            if header is None:
                raise UsageError(f"{name} is empty: not a telemetry file")
            missing = [c for c in NEEDED if c not in header]
            if missing:
                raise UsageError(f"{name} is not a rip-daemon telemetry CSV (missing columns: {', '.join(missing)})")
            cols: dict[str, list] = {c: [] for c in header}
            if len(cols) != len(header):
                raise UsageError(f"{name} is not a rip-daemon telemetry CSV (a column is named twice)")
            index = list(enumerate(header))
            for row in reader:
                if not row:
                    continue
                if len(row) != len(header):
                    raise UsageError(f"{name} line {reader.line_num}: {len(row)} fields, the header has {len(header)}")
                for i, col in index:
                    value = row[i]
                    if col in _TEXT:
                        cols[col].append(value)
                    else:
                        cols[col].append(_number(value, name, reader.line_num, col))
        except UnicodeDecodeError:
            raise UsageError(f"{name} is not a rip-daemon telemetry CSV (not ASCII text)") from None
        except csv.Error as exc:
            raise UsageError(f"{name} is not a readable CSV ({first_line(exc, 80)})") from None
    return cols


def _whole_lines(f):
    """The file's lines, without a last one that has no newline: a row cut by a crash is dropped
    whole, never read as a shorter number."""
    for line in f:
        if line.endswith("\n"):
            yield line


def _number(text: str, name: str, line: int, col: str) -> float:
    if text == "":
        return math.nan
    try:
        return float(text)
    except ValueError:
        shown = text if len(text) <= 30 else text[:27] + "..."
        raise UsageError(f"{name} line {line}: column {col} is not a number ({shown!r})") from None


def pyplot(needed_by: str) -> Any:
    """matplotlib.pyplot on the file-only Agg backend, or a UsageError saying what needs it."""
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise UsageError(f"{needed_by} needs matplotlib: pip install 'rip-daemon[plot]'") from None
    return plt


def require_folder(option: str, path: Optional[str]) -> None:
    """Refuse an output path whose folder does not exist, before any work is done."""
    if path and not Path(path).resolve().parent.is_dir():
        raise UsageError(f"{option} {path}: its folder does not exist")


def plot_run(csv_path: str, output: Optional[str] = None) -> str:
    """Draw angles with the reference, velocities with their estimates, and the voltage."""
    try:
        data = read_telemetry(csv_path)
    except OSError as exc:
        raise UsageError(f"cannot read telemetry {csv_path}: {exc.strerror or exc}") from None
    if not data["t"]:
        raise UsageError(f"{csv_path} has a header but no rows: nothing to draw")
    plt = pyplot("plot")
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
