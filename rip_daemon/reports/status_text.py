"""`status` for a person: rounded, with units and degrees, and never a crash on a null (an
unconfirmed voltage or an angle not read yet is shown as "unknown")."""

from __future__ import annotations

import math
from typing import Any, Optional


def _angle(value: Optional[float]) -> str:
    if value is None:
        return "unknown"
    return f"{value:+.3f} rad ({math.degrees(value):+.1f} deg)"


def _num(value: Optional[float], fmt: str, unit: str) -> str:
    return "unknown" if value is None else f"{format(value, fmt)} {unit}"


def status_text(status: dict[str, Any]) -> str:
    """Three lines: state and angles; the voltage and the fault; timing."""
    t = status["timing"]
    u = "unknown (not confirmed by the device)" if status["u"] is None else f"{status['u']:+.2f} V"
    fault = status["fault"] or "none"
    if status.get("fault_latched"):
        fault += " (latched: stop to clear)"
    return "\n".join([
        f"state {status['state']}  t {_num(status['t'], '.2f', 's')}  alpha {_angle(status['alpha'])}  "
        f"beta {_angle(status['beta'])}  r {_angle(status['r'])}"
        + (f"  target {_angle(status['target'])}" if status.get("target") is not None else ""),
        f"u {u}  fault: {fault}",
        f"ticks {t['ticks']}  overruns {t['overruns']}  latency p50/p99/max "
        f"{_num(t['latency_us_p50'], '.0f', 'us')} / {_num(t['latency_us_p99'], '.0f', 'us')} / "
        f"{_num(t['latency_us_max'], '.0f', 'us')}",
    ])
