"""Swing-up and shaped moves, shown: the figures and the results block of docs/experiments.md
section 4 (issue 11).

- docs/img/swing-up.png: `config/show-sim.yaml` run through `simulate` for 60 s (swing-up, the
  paper's schedule shaped, a push at 45 s, the recovery): angles, voltage with its limits, mode.
- docs/img/shaped-move.png: a full turn on the same rig, shaped and fed forward, against the
  profile alone and a raw step: arm, lean, voltage.
- The results block: read from docs/benchmarks/swing_up.json and shaping.json, the JSON that
  `python benchmarks/run_all.py --only swing_up shaping` keeps (run that first; nothing here is
  typed by hand).

    python docs/tools/swing_and_moves.py
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
TOOLS = Path(__file__).resolve().parent
for _p in (str(ROOT), str(TOOLS), str(ROOT / "benchmarks")):
    if _p not in sys.path:
        sys.path.insert(0, _p)

import numpy as np  # noqa: E402

import shaping as shaping_benchmark  # noqa: E402
from experiments import md_table, update_block  # noqa: E402
from rip_daemon.config import ShapingConfig, load_config  # noqa: E402
from rip_daemon.reports.plot import pyplot  # noqa: E402
from rip_daemon.reports.plot import read_telemetry  # noqa: E402
from rip_daemon.run.simulate import run_simulation  # noqa: E402

SHOW = ROOT / "config" / "show-sim.yaml"
IMG = ROOT / "docs" / "img"
DOC = ROOT / "docs" / "experiments.md"
BENCH = ROOT / "docs" / "benchmarks"
STATE_COLOURS = {"swinging_up": "#f6d7a7", "balancing": "#d9ead3", "fault": "#f4cccc", "waiting_upright": "#eeeeee"}


def shade_states(ax, t, states) -> None:
    start = 0
    for i in range(1, len(states) + 1):
        if i == len(states) or states[i] != states[start]:
            colour = STATE_COLOURS.get(states[start])
            if colour:
                ax.axvspan(t[start], t[min(i, len(t) - 1)], color=colour, lw=0, zorder=0)
            start = i


def swing_up_figure(tmp_csv: Path) -> dict:
    config = load_config(SHOW)
    result = run_simulation(config, duration=60.0, telemetry_path=str(tmp_csv))
    data = read_telemetry(tmp_csv)
    t = np.asarray(data["t"])
    states = data["state"]
    plt = pyplot("docs/tools/swing_and_moves.py")
    fig, axes = plt.subplots(3, 1, figsize=(11, 8), sharex=True)
    beta = np.remainder(np.asarray(data["beta_true"]) + np.pi, 2 * np.pi) - np.pi
    axes[0].plot(t, data["alpha_true"], label="alpha (arm, true)", color="tab:blue")
    axes[0].plot(t, data["r"], "--", label="r (reference)", color="black", lw=1)
    axes[0].set_ylabel("rad")
    axes[1].plot(t, beta, label="beta (pendulum, true; 0 upright, +/-pi hanging)", color="tab:red")
    axes[1].set_ylabel("rad")
    axes[2].plot(t, data["u"], label="u (the driver's output, with the deadband and friction feedforward)",
                 color="tab:green", lw=0.8)
    for v in (config.limits.voltage, -config.limits.voltage):
        axes[2].axhline(v, color="grey", ls=":", lw=1)
    axes[2].set_ylabel("V")
    axes[2].set_xlabel("t (s)")
    for ax in axes:
        shade_states(ax, t, states)
        ax.legend(loc="upper right", fontsize=8)
        ax.grid(alpha=0.3)
    push = config.driver.settings.pushes[0]
    axes[1].axvline(push.at, color="black", lw=1)
    axes[1].annotate("push", (push.at, 0), xytext=(push.at + 0.5, -2.5), fontsize=8)
    handles = [plt.Rectangle((0, 0), 1, 1, color=c) for c in STATE_COLOURS.values()]
    fig.legend(handles, list(STATE_COLOURS), loc="lower center", ncol=4, fontsize=8, title="state (shading)")
    fig.suptitle(f"config/show-sim.yaml: swing-up, caught after {result['swing_up_s']:.2f} s; the paper's schedule, "
                 f"shaped; pushed at {push.at:g} s; {result['catches']} catches, {result['falls']} fall", fontsize=10)
    fig.tight_layout(rect=(0, 0.07, 1, 0.96))
    fig.savefig(IMG / "swing-up.png", dpi=90)
    plt.close(fig)
    return result


def shaped_move_figure() -> None:
    base = load_config(SHOW)
    shipped = base.reference.shaping
    plt = pyplot("docs/tools/swing_and_moves.py")
    fig, axes = plt.subplots(3, 1, figsize=(11, 8), sharex=True)
    cases = (("s_curve, fed forward (shipped)", shipped, True, "tab:blue"),
             ("s_curve, profile only", shipped, False, "tab:orange"),
             ("raw step", ShapingConfig(kind="none"), True, "tab:red"))
    for label, shaping, ff, colour in cases:
        rows = []
        config = shaping_benchmark.move_config(base, shaping)

        class Probe:
            def poll(self, loop) -> None:
                x = loop.driver.ground_truth()
                rows.append((loop.t, x[0], math.remainder(x[1], 2 * math.pi), loop.driver.output_voltage, loop.r))

        from rip_daemon.run.clock import VirtualClock
        from rip_daemon.run.session import build_session, default_controller
        factory = None if ff else (lambda design, limit, c=config: shaping_benchmark.ProfileOnly(default_controller(c, design)))
        session = build_session(config, VirtualClock(), engage_at_once=True, services=[Probe()], controller_factory=factory)
        session.run(5.0)
        a = np.array(rows)
        cut = np.flatnonzero(np.abs(a[:, 2]) > base.limits.pendulum_angle)
        end = cut[0] + 1 if len(cut) else len(a)  # after a fall the curves mean nothing
        axes[0].plot(a[:end, 0], a[:end, 1], label=f"alpha, {label}", color=colour)
        axes[1].plot(a[:end, 0], a[:end, 2], label=f"beta, {label}", color=colour)
        axes[2].plot(a[:end, 0], a[:end, 3], label=f"u, {label}", color=colour, lw=0.8)
        if ff and shaping.kind != "none":
            axes[0].plot(a[:, 0], a[:, 4], "--", color="black", lw=1, label="r (the shaped reference)")
    for v in (0.1, -0.1):
        axes[1].axhline(v, color="grey", ls=":", lw=1)
    axes[1].annotate("goal |beta| < 0.1 rad", (3.5, 0.1), fontsize=8)
    for v in (base.limits.voltage, -base.limits.voltage):
        axes[2].axhline(v, color="grey", ls=":", lw=1)
    axes[0].set_ylabel("rad")
    axes[1].set_ylabel("rad")
    axes[2].set_ylabel("V")
    axes[2].set_xlabel("t (s); the step is asked for at 0, the pendulum leans first")
    for ax in axes:
        ax.legend(loc="upper right", fontsize=8)
        ax.grid(alpha=0.3)
    fig.suptitle("A full turn (2 pi) on the realistic rig of config/show-sim.yaml (curves end where a run fell)",
                 fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.96))
    fig.savefig(IMG / "shaped-move.png", dpi=90)
    plt.close(fig)


def cell(v) -> str:
    """A table cell: '-' for None, pipes escaped."""
    return "-" if v is None else str(v).replace("|", "\\|")


def results_block(show: dict) -> str:
    swing = json.loads((BENCH / "swing_up.json").read_text())
    shape = json.loads((BENCH / "shaping.json").read_text())
    s, m = swing["result"], shape["result"]
    lines = [f"Made from `{swing['command']}` ({swing['finished']}, {swing['git']}) and `{shape['command']}` "
             f"({shape['finished']}, {shape['git']}); the figures by `python docs/tools/swing_and_moves.py`.", ""]
    lines += [f"**Swing-up** ({s['trials']} rigs, seed {s['seed']}): balanced within {s['criteria']['swing_up_within_s']:g} s "
              f"with |u| and the arm within their limits in **{s['swing_up_goal_met']} of {s['trials']}**; "
              f"balanced again within {s['criteria']['recover_within_s']:g} s of a push in "
              f"**{s['recovered_after_push']} of {s['trials']}**. After the hard push (a stress test beyond "
              f"the goal): {s['recovered_after_hard_push']} of {s['trials']}.", ""]
    rows = []
    for name, key in (("first catch (s)", "catch_s"), ("balanced from (s)", "balanced_at_s"),
                      ("arm travel while swinging up (rad)", "arm_travel_rad"), ("back up after the push (s)", "recovery_s"),
                      ("back up after the hard push (s)", "hard_push_recovery_s")):
        d = s[key]
        rows.append([name, d["min"], d["p50"], d["p95"], d["max"]])
    lines += [md_table(["", "min", "median", "p95", "max"], rows), ""]
    fell = [r for r in s["runs"] if r["fault"]]
    lines += [f"Runs with a fall before they balanced: {len(fell)}"
              + (" (" + "; ".join(f"rig {r['index']}: {cell(r['fault'])}" for r in fell) + ")" if fell else "") + ".", ""]
    hard = [r for r in s["runs"] if not r["hard_push"]["goal_met"]]
    if hard:
        lines += ["Not back up after the hard push: " + "; ".join(
            f"rig {r['index']} ({cell(r['hard_push']['latched_fault'] or 'not balanced in time')}, the arm reached "
            f"{r['hard_push']['max_abs_arm_rad']} rad)" for r in hard) + ".", ""]
    rows = [[name, cell(c["t_2_98_s"]), c["overshoot_rad"], c["max_abs_beta_rad"], c["max_abs_u_v"],
             cell(c["final_error_rad"]), cell(c["fault"] or "none"), "yes" if c["meets_goal"] else "no"]
            for name, c in m["cases"].items()]
    lines += ["**A full turn (2 pi)**, goal: 2-98 % in 1.6 s or less, |beta| < 0.1 rad, |u| <= 10 V, within 0.02 rad:",
              "", md_table(["case", "2-98 % (s)", "overshoot (rad)", "max abs beta (rad)", "max abs u (V)",
                            "error 4 s after (rad)", "fault", "goal"], rows), ""]
    r = m["shipped_on_rigs"]
    lines += [f"The shipped shaping on {r['rigs']} rigs within +/-10 % (not part of the goal): meets it on "
              f"{r['meets_goal']}; at worst 2-98 % {r['t_2_98_s_max']} s, |beta| {r['max_abs_beta_rad_max']} rad, "
              f"|u| {r['max_abs_u_v_max']} V, final error {r['final_error_rad_max']} rad.", ""]
    lines += [f"The whole show (`config/show-sim.yaml`, 60 s): caught after {show['swing_up_s']:.2f} s, "
              f"{show['catches']} catches, {show['falls']} fall (the push); every schedule step reached "
              f"({', '.join('yes' if st['reached'] else 'no' for st in show['steps'])}).", ""]
    return "\n".join(lines)


def main() -> None:
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        show = swing_up_figure(Path(tmp) / "show.csv")
    shaped_move_figure()
    update_block(DOC, "swing-and-moves", results_block(show))
    print("wrote docs/img/swing-up.png, docs/img/shaped-move.png and the swing-and-moves block of docs/experiments.md")


if __name__ == "__main__":
    main()
