"""`status` for a person: rounded, with units and degrees, and never a crash on a null (an
unconfirmed voltage or an angle not read yet is shown as "unknown")."""

from __future__ import annotations

import math
from typing import Any, Optional


def angle_text(value: Optional[float]) -> str:
    """rad and degrees, or "unknown" for a null."""
    if value is None:
        return "unknown"
    return f"{value:+.3f} rad ({math.degrees(value):+.1f} deg)"


def number_text(value: Optional[float], fmt: str, unit: str) -> str:
    """A number with its unit, or "unknown" for a null."""
    return "unknown" if value is None else f"{format(value, fmt)} {unit}"


def status_text(status: dict[str, Any]) -> str:
    """Three lines: state and angles; the voltage and the fault; timing."""
    t = status["timing"]
    u = "unknown (not confirmed by the device)" if status["u"] is None else f"{status['u']:+.2f} V"
    fault = status["fault"] or "none"
    if status.get("fault_latched"):
        fault += " (latched: stop to clear)"
    return "\n".join([
        f"state {status['state']}  t {number_text(status['t'], '.2f', 's')}  alpha {angle_text(status['alpha'])}  "
        f"beta {angle_text(status['beta'])}  r {angle_text(status['r'])}"
        + (f"  planned end {angle_text(status['target'])}" if status.get("target") is not None else ""),
        f"u {u}  fault: {fault}",
        f"ticks {t['ticks']}  overruns {t['overruns']}  latency p50/p99/max "
        f"{number_text(t['latency_us_p50'], '.0f', 'us')} / {number_text(t['latency_us_p99'], '.0f', 'us')} / "
        f"{number_text(t['latency_us_max'], '.0f', 'us')}",
    ])
