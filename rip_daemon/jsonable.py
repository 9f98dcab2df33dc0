"""The one JSON sanitiser: numpy values, complex numbers and non-finite floats made strict JSON.

Used by every --json output and by the control socket's replies. It imports no numpy (numpy
arrays and scalars are recognised by their `tolist`), so `status` and `stop` stay light.
"""

from __future__ import annotations

import math
from typing import Any


def plain(value: Any) -> Any:
    """`value` with arrays as lists, complex as [re, im], NaN and infinities as None, recursively."""
    if value is None or isinstance(value, bool):
        return value
    if isinstance(value, str):
        return value if type(value) is str else str(value)  # an enum's text, e.g. State.FAULT -> "fault"
    if isinstance(value, int):
        return value
    if isinstance(value, float):  # numpy's float64 is a float too: made a plain one
        return float(value) if math.isfinite(value) else None
    if isinstance(value, complex):
        return [plain(value.real), plain(value.imag)]
    if isinstance(value, dict):
        return {k: plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    tolist = getattr(value, "tolist", None)  # numpy arrays and scalars
    if callable(tolist):
        return plain(tolist())
    return str(value)
