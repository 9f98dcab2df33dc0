"""`commission --report DIR`: a markdown report of every step, with its figures (the `plot` extra)."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Optional

import numpy as np


def write_report(folder: str, result: dict[str, Any], recordings: list[Any], fit: Any, period_s: float,
                 samples: list[dict[str, Any]], verify_rows: Optional[list[list[float]]]) -> list[str]:
    """Write DIR/commission.md and its pictures; the files written."""
    from rip_daemon.reports.plot import pyplot

    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    plt = pyplot("--report")
    written = []
    from rip_daemon.identify.plot import draw_fit

    draw_fit(recordings, fit, period_s, str(out / "identification.png"))
    written.append("identification.png")
    if samples:   # none when commission was refused before its check
        _draw_check(plt, samples, str(out / "robustness.png"))
        written.append("robustness.png")
    if verify_rows:
        _draw_verify(plt, verify_rows, str(out / "verification.png"))
        written.append("verification.png")
    (out / "commission.md").write_text(markdown(result, written))
    return ["commission.md", *written]


def markdown(result: dict[str, Any], pictures: list[str]) -> str:
    ident, check, signs = result["identified"], result.get("check"), result["signs"]
    out = f"tuned config: `{result['output']}`" if result.get("output") else "no config was written"
    lines = ["# Commissioning report", "", f"Config in: `{result['config']}`; {out}.", "",
             "## 1. Signs and zeros", "",
             f"Hanging pendulum read {signs['hanging_rad']:+.3f} rad from pi; the arm pulse moved the arm "
             f"{signs['arm_move_rad']:+.3f} rad; correlation with the model: arm {signs['arm_correlation']:+.2f}, "
             f"pendulum {signs['pendulum_correlation']:+.2f}.", "", "## 2. Identification", "",
             "| parameter | value | 95 % interval |", "|---|---|---|"]
    for name, value in ident["plant"].items():
        interval = ident["confidence"].get(name)
        lines.append(f"| {name} | {value:.5g} | " + (f"{interval[0]:.5g} .. {interval[1]:.5g}" if interval else "given") + " |")
    for name, value in (("arm_coulomb", ident["friction"]["arm_coulomb"]), ("deadband", ident["amplifier"]["deadband"])):
        lo, hi = ident["confidence"][name]
        lines.append(f"| {name} | {value:.4g} | {lo:.4g} .. {hi:.4g} |")
    held = ident["residual_rms"]["held_out"]
    lines += ["", f"Residual RMS {1e3 * ident['residual_rms']['fit']:.2f} mrad fitted"
              + (f", {1e3 * held:.2f} mrad held out." if held is not None else "."), ""]
    if "identification.png" in pictures:
        lines += ["![measured against modelled](identification.png)", ""]
    refused = [f"**Refused** (exit 5): {result['refused']}; no config was written."] if result.get("refused") else []
    if check is None:   # refused before the check (the model did not fit, or no usable design)
        return "\n".join(lines + refused) + "\n"
    m = check["margins"]
    lines += ["## 3-4. Design and check", "",
              f"Margins at the plant input: phase {m['phase_margin_deg']:.1f} deg, delay "
              f"{1e3 * (m['delay_margin_s'] or 0):.1f} ms, gain {m['gain_margin_lower'] or 0:.2f}x to "
              f"{m['gain_margin_upper'] or 0:.2f}x.", "",
              f"{check['passed']} of {check['samples']} rigs drawn from the identified uncertainty passed "
              f"({100 * check['fraction']:.1f} %, {'balance and swing-up' if check['swing_up'] else 'balance'}; "
              f"seed {check['seed']})."]
    for attempt in check["attempts"]:
        lines.append(f"- {attempt['design']}: {100 * attempt['fraction']:.1f} %")
    if "robustness.png" in pictures:
        lines += ["", "![the sampled rigs](robustness.png)"]
    v = result.get("verify")
    if refused:   # the check ran and no design passed it: the report ends here
        return "\n".join(lines + ["", *refused]) + "\n"
    lines += ["", "## 6. Verification on the rig", ""]
    if v is None:
        lines.append("Not run (`--no-verify`).")
    else:
        lines += ["| figure | value |", "|---|---|"]
        for key in ("swing_up_s", "hold_error_rad", "move_error_rad", "return_error_rad", "max_abs_beta_rad"):
            value = v.get(key)
            lines.append(f"| {key} | {value:.4f} |" if isinstance(value, float) else f"| {key} | {value} |")
        lines += ["", f"Verdict: {'passed' if v['passed'] else 'failed: ' + str(v['why'])}."]
        if "verification.png" in pictures:
            lines += ["", "![the verification run](verification.png)"]
    return "\n".join(lines) + "\n"


def _draw_check(plt: Any, samples: list[dict[str, Any]], path: str) -> None:
    fig, ax = plt.subplots(figsize=(6, 4.5))
    ok = [s for s in samples if s["passed"]]
    bad = [s for s in samples if not s["passed"]]
    for group, colour, label in ((ok, "tab:green", "passed"), (bad, "tab:red", "failed")):
        if group:
            ax.scatter([s["arm_coulomb"] for s in group], [s["deadband"] for s in group], s=12, c=colour, label=label)
    ax.set_xlabel("arm Coulomb friction drawn (N m)")
    ax.set_ylabel("deadband drawn (V)")
    ax.legend()
    ax.set_title("rigs drawn from the identified uncertainty")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _draw_verify(plt: Any, rows: list[list[float]], path: str) -> None:
    data = np.asarray(rows, dtype=float)
    fig, axes = plt.subplots(2, 1, figsize=(10, 5.5), sharex=True)
    axes[0].plot(data[:, 0], data[:, 2], lw=1.0, label="alpha")
    axes[0].plot(data[:, 0], data[:, 1], lw=1.0, ls="--", label="r")
    axes[0].set_ylabel("arm (rad)")
    axes[0].legend(loc="upper right")
    axes[1].plot(data[:, 0], np.remainder(data[:, 3] + np.pi, 2 * np.pi) - np.pi, lw=1.0)
    axes[1].set_ylabel("beta (rad)")
    axes[1].set_xlabel("t (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
