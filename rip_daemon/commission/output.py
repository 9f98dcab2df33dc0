"""Commissioning step 5: the tuned config written whole, with a header that says where it came from.

The file appears complete or not at all: the text goes to a temporary file beside it, which is
then hard-linked to the name (the link fails if the name exists, so nothing is ever overwritten)
and removed. An interrupted commission leaves neither a partial config nor a temporary behind.
"""

from __future__ import annotations

import datetime
import os
import subprocess
import tempfile
from pathlib import Path
from typing import Any, Optional

import yaml


def commit_of_checkout() -> str:
    """The rip-daemon checkout's commit (with `+changes` when its tree differs), or 'unknown'."""
    root = Path(__file__).resolve().parents[2]
    try:
        commit = subprocess.run(["git", "-C", str(root), "rev-parse", "--short=12", "HEAD"], capture_output=True,
                                text=True, timeout=5, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=5, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return commit + ("+changes" if dirty else "")


def header(identified: dict[str, Any], check: dict[str, Any], stated: list[str], source: str,
           now: Optional[datetime.datetime] = None) -> str:
    """The comment block at the top of the tuned config."""
    now = now or datetime.datetime.now(datetime.timezone.utc)
    lines = [f"tuned by rip-daemon commission on {now.strftime('%Y-%m-%d %H:%M UTC')}, commit {commit_of_checkout()},",
             f"from {source}.", "identified (95 % intervals):"]
    conf = identified["confidence"]
    for name, value in identified["plant"].items():
        interval = conf.get(name)
        lines.append(f"  {name} {value:.5g}" + (f" [{interval[0]:.5g}, {interval[1]:.5g}]" if interval else " (given)"))
    for name, value in (("arm_coulomb (N m)", identified["friction"]["arm_coulomb"]),
                        ("deadband (V)", identified["amplifier"]["deadband"])):
        key = name.split()[0]
        lo, hi = conf[key]
        lines.append(f"  {name} {value:.4g} [{lo:.4g}, {hi:.4g}]")
    held = identified["residual_rms"]["held_out"]
    lines.append(f"residual RMS {1e3 * identified['residual_rms']['fit']:.2f} mrad fitted"
                 + (f", {1e3 * held:.2f} mrad held out" if held is not None else ""))
    lines.append(f"robustness: {check['passed']}/{check['samples']} rigs drawn from the identified uncertainty balanced"
                 + (" and swung up" if check["swing_up"] else "") + f" ({100 * check['fraction']:.1f} %)")
    m = check["margins"]
    if m.get("phase_margin_deg") is not None:
        lines.append(f"margins: phase {m['phase_margin_deg']:.1f} deg, delay {1e3 * (m['delay_margin_s'] or 0):.1f} ms, "
                     f"gain {m.get('gain_margin_lower') or 0:.2f}x to {m.get('gain_margin_upper') or 0:.2f}x")
    for step in check.get("retuned", []):
        lines.append(f"retuned: {step}")
    lines.extend(f"default: {s}" for s in stated)
    return "".join(f"# {line}\n" for line in lines)


def config_text(head: str, data: dict[str, Any]) -> str:
    order = ["plant", "loop", "controller", "limits", "reference", "driver", "telemetry", "control"]
    ordered = {k: data[k] for k in order if k in data}
    ordered.update({k: v for k, v in data.items() if k not in ordered})
    return head + yaml.safe_dump(ordered, sort_keys=False, default_flow_style=None)


def write_new(path: str, text: str) -> None:
    """Write `text` at `path`, whole, never over an existing file (FileExistsError if it exists)."""
    target = Path(path)
    fd, temporary = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".partial", dir=target.parent or ".")
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.link(temporary, target)    # atomic; refuses an existing name
    finally:
        os.unlink(temporary)
