"""The paper's experiments (Sections 4.2.2, 4.2.3) and observer vs differentiation, through the daemon's loop.

Every run goes through the project's own path, `rip_daemon.run.simulate.run_simulation` on a
virtual clock; a different velocity estimator is passed as its `controller_factory` (any
`rip_daemon.control.interface.Controller`).
Tables go to docs/experiments-results.md (and to the marked blocks of docs/experiments.md),
plots to docs/img/*.png, the markdown also to stdout.

    python docs/tools/experiments.py all            # everything, a few minutes, one process
    python docs/tools/experiments.py disturbance    # one section
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import re
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Optional, Sequence

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
TOOLS = Path(__file__).resolve().parent
for _p in (str(ROOT), str(TOOLS)):
    if _p not in sys.path:
        sys.path.insert(0, _p)

from estimators import BackwardDifferenceLqrController, FilteredDifferenceLqrController  # noqa: E402
from hal.sim.config import DisturbanceConfig  # noqa: E402
from rip_daemon.config import Config, DriverConfig, ReferenceConfig, load_config  # noqa: E402
from rip_daemon.control.observer_lqr import ObserverLqrController  # noqa: E402
from rip_daemon.control.design import Design  # noqa: E402
from rip_daemon.reports.plot import read_telemetry  # noqa: E402
from rip_daemon.control.reference import Step  # noqa: E402
from rip_daemon.run.session import design_from_config  # noqa: E402
from rip_daemon.run.simulate import run_simulation  # noqa: E402

BASE_CONFIG = ROOT / "config" / "paper-sim.yaml"
EXPERIMENT_CONFIG = ROOT / "config" / "paper-experiment.yaml"
DOCS = ROOT / "docs"
RESULTS_MD = DOCS / "experiments-results.md"
NARRATIVE_MD = DOCS / "experiments.md"
SCRIPT = "python docs/tools/experiments.py"

DEFAULT_SUBSTEPS = 20
FREQUENCIES_HZ = (1.0, 10.0, 50.0, 100.0, 200.0)
SINE_AMPLITUDE_V = 1.5      # d2(t) = 1.5 sin(2 pi f t)
RANDOM_AMPLITUDE_V = 0.5    # d1: uniform in [-0.5, 0.5] V, a new value f times a second
BALANCE_START = (0.0, 0.02, 0.0, 0.0)
DISTURBANCE_DURATION_S = 60.0
RECORD_FROM_S = 5.0         # the paper records from the 5th second on
PAPER_TRACKING_LIMIT_RAD = 1.4
PAPER_UNDERSHOOT_AT_LIMIT_RAD = 0.3
STEP_AT_S = 0.5             # single-step runs: step 0.5 s after engaging from exact rest
STEP_WINDOW_S = 10.0        # then 10 s to settle
NOISE_LEVELS_RAD = (0.0, 0.001, 0.003)
PRIMARY_NOISE_RAD = 0.001
OBSERVER_DURATION_S = 25.0
OBSERVER_STEPS = ((5.0, math.pi / 4), (15.0, -math.pi / 4))
ERROR_FROM_S = 1.0          # velocity errors from 1 s on (every estimator past its start-up)
NOISE_SEED = 7
FINE_COUNTS = 1 << 22     # 'ideal' encoders, to separate quantisation from integration effects

ControllerFactory = Callable[[Design, float], Any]


# ----- config variants ---------------------------------------------------------------------
def with_sim(config: Config, **changes: Any) -> Config:
    """The config with fields of driver.sim replaced (the sim driver selected)."""
    sim = dataclasses.replace(config.driver.sections["sim"], **changes)
    return dataclasses.replace(config, driver=DriverConfig(kind="sim", sections=dict(config.driver.sections, sim=sim)))


def with_limits(config: Config, **changes: Any) -> Config:
    """The config with fields of limits replaced."""
    return dataclasses.replace(config, limits=dataclasses.replace(config.limits, **changes))


def with_steps(config: Config, steps: Sequence[tuple[float, float]]) -> Config:
    """The config with the reference replaced by steps (at, amplitude)."""
    return dataclasses.replace(config, reference=ReferenceConfig(steps=tuple(Step(at=a, amplitude=s) for a, s in steps)))


def sim_settings(config: Config) -> Any:
    """The config's driver.sim section."""
    return config.driver.sections["sim"]


# ----- running through the loop ------------------------------------------------------------
def run_with_controller(config: Config, factory: ControllerFactory, *, duration: Optional[float] = None,
                        initial_state: Optional[Sequence[float]] = None,
                        telemetry_path: Optional[str] = None) -> dict[str, Any]:
    """run_simulation with `factory`'s controller in the loop (the loop resets it at the first reading)."""
    return run_simulation(config, duration=duration, initial_state=initial_state,
                          telemetry_path=telemetry_path, controller_factory=factory)


def telemetry_stats(path: str | Path, t_from: float = 0.0) -> dict[str, float]:
    """RMS and extremes over the balancing rows of a telemetry CSV with t >= t_from (true state where known)."""
    cols = read_telemetry(path)
    keep = np.array([s == "balancing" for s in cols["state"]]) & (np.asarray(cols["t"]) >= t_from - 1e-9)
    c = {k: np.asarray(v, dtype=float)[keep] for k, v in cols.items() if k not in ("state", "fault")}
    n = int(keep.sum())
    if n == 0:
        return {"rows": 0}

    def rms(x: np.ndarray) -> float:
        return float(np.sqrt(np.mean(x * x)))

    return {
        "rows": n,
        "t_last": float(c["t"][-1]),
        "max_abs_beta_true": float(np.max(np.abs(c["beta_true"]))),
        "rms_alpha_true": rms(c["alpha_true"]),
        "rms_alpha_err_true": rms(c["alpha_true"] - c["r"]),
        "rms_beta_true": rms(c["beta_true"]),
        "rms_u": rms(c["u"]),
        "max_abs_u": float(np.max(np.abs(c["u"]))),
        "rms_alpha_dot_true": rms(c["alpha_dot_true"]),
        "rms_beta_dot_true": rms(c["beta_dot_true"]),
        "rms_alpha_dot_err": rms(c["alpha_dot_hat"] - c["alpha_dot_true"]),
        "rms_beta_dot_err": rms(c["beta_dot_hat"] - c["beta_dot_true"]),
    }


def _tmp_csv(tmpdir: str, name: str) -> str:
    """A telemetry path inside the run's temporary directory."""
    return str(Path(tmpdir) / f"{name}.csv")


# ----- markdown helpers ------------------------------------------------------------------
def md_table(headers: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """A GitHub markdown table."""
    out = ["| " + " | ".join(headers) + " |", "|" + "|".join("---" for _ in headers) + "|"]
    out += ["| " + " | ".join(str(v) for v in row) + " |" for row in rows]
    return "\n".join(out)


def f3(x: Optional[float], digits: int = 4) -> str:
    """A number to `digits` significant figures, or a dash."""
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    return f"{x:.{digits}g}"


def pct(x: Optional[float]) -> str:
    """A fraction as a percentage with one decimal."""
    return "-" if x is None else f"{100.0 * x:.1f} %"


def yes_no(b: bool) -> str:
    """`yes` or `no`."""
    return "yes" if b else "no"


def update_block(path: Path, name: str, body: str, create_header: Optional[str] = None) -> bool:
    """Replace the text between `<!-- BEGIN name -->` and `<!-- END name -->` (append it when missing)."""
    begin, end = f"<!-- BEGIN {name} -->", f"<!-- END {name} -->"
    block = f"{begin}\n{body.rstrip()}\n{end}"
    if path.exists():
        text = path.read_text(encoding="utf-8")
    elif create_header is not None:
        text = create_header
    else:
        return False
    pattern = re.compile(re.escape(begin) + r".*?" + re.escape(end), re.S)
    if pattern.search(text):
        text = pattern.sub(lambda _m: block, text)
    elif create_header is not None:
        text = text.rstrip() + "\n\n" + block + "\n"
    else:
        return False
    path.write_text(text, encoding="utf-8")
    return True


def provenance() -> str:
    """The git commit and any uncommitted changes to the code the results depend on."""
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                              text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "rip_daemon", "hal", "config"], cwd=ROOT,
                               capture_output=True, text=True, check=True).stdout.split("\n")
        changed = sorted(line[3:] for line in dirty if line.strip())
    except (OSError, subprocess.CalledProcessError):
        return "git state unknown"
    text = f"git HEAD `{head}`"
    if changed:
        text += "; uncommitted changes in: " + ", ".join(f"`{c}`" for c in changed)
    return text


@dataclass
class Options:
    """What every experiment needs to know from the command line."""

    substeps: int = DEFAULT_SUBSTEPS
    check_substeps: bool = True
    plots: bool = True
    write: bool = True
    base: Path = BASE_CONFIG


def base_config(opts: Options) -> Config:
    """paper-sim.yaml on the sim driver at the chosen substeps."""
    return with_sim(load_config(opts.base), substeps=opts.substeps)


def _plt():
    """matplotlib.pyplot on the Agg backend, or None when matplotlib is missing."""
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return None
    return plt


# ----- a. disturbances (Section 4.2.2) ----------------------------------------------------------
def linear_sine_response(design: Design, frequency: float, amplitude: float) -> dict[str, Optional[float]]:
    """Amplitudes of alpha and beta under amplitude*sin(2 pi f t) V at the plant input, from the linear model.

    `open_*`: the continuous plant alone, no feedback (its own low-pass). `loop_*`: the sampled
    loop (ZOH plant, the project's discrete observer and K) with the disturbance taken as held
    over each period; only below the Nyquist frequency, where a sampled model means something.
    """
    from furuta.linear import C_MATRIX

    w = 2.0 * math.pi * frequency
    g = np.linalg.solve(1j * w * np.eye(4) - design.A, design.B).ravel() * amplitude
    out: dict[str, Optional[float]] = {"open_alpha": float(abs(g[0])), "open_beta": float(abs(g[1])),
                                       "loop_alpha": None, "loop_beta": None}
    period = design.period_s
    if frequency < 0.5 / period - 1e-9:
        l_d = getattr(design, "L_d", design.L)
        k_a, k_b = design.K[:, :2], design.K[:, 2:]
        u_x = -(k_a + k_b @ l_d) @ C_MATRIX
        u_eta = -k_b
        m = np.vstack([np.hstack([design.Ad + design.Bd @ u_x, design.Bd @ u_eta]),
                       np.hstack([design.Gamma_y @ C_MATRIX + design.Gamma_u @ u_x, design.Phi + design.Gamma_u @ u_eta])])
        e = np.vstack([design.Bd, np.zeros((2, 1))])
        z = np.exp(1j * w * period)
        gl = np.linalg.solve(z * np.eye(6) - m, e).ravel() * amplitude
        out["loop_alpha"], out["loop_beta"] = float(abs(gl[0])), float(abs(gl[1]))
    return out


def disturbance_run(config: Config, kind: Optional[str], frequency: Optional[float], substeps: int,
                    tmpdir: str, counts: Optional[int] = None) -> dict[str, Any]:
    """One 60 s balancing run under one disturbance (None: undisturbed); `counts` overrides the encoders."""
    dist = None
    if kind is not None:
        amp = SINE_AMPLITUDE_V if kind == "sine" else RANDOM_AMPLITUDE_V
        dist = DisturbanceConfig(kind=kind, amplitude=amp, frequency=frequency)
    changes: dict[str, Any] = {"substeps": substeps, "disturbance": dist}
    if counts is not None:
        changes["encoder_counts_per_rev"] = counts
    cfg = with_steps(with_sim(config, **changes), ())
    csv_path = _tmp_csv(tmpdir, f"dist-{kind}-{frequency}-{substeps}-{counts}")
    res = run_simulation(cfg, duration=DISTURBANCE_DURATION_S, initial_state=BALANCE_START, telemetry_path=csv_path)
    stats = telemetry_stats(csv_path, RECORD_FROM_S)
    return {"kind": kind or "none", "frequency": frequency, "substeps": substeps,
            "counts": sim_settings(cfg).encoder_counts_per_rev, "fell": res["fell"], "fault": res["fault"],
            "max_abs_beta_run": res["max_abs_beta"], **stats}


def disturbance_sweep(config: Config, substeps: int, tmp: str, counts: Optional[int] = None
                      ) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """The undisturbed baseline and both kinds at every frequency."""
    baseline = disturbance_run(config, None, None, substeps, tmp, counts)
    rows = [disturbance_run(config, kind, f, substeps, tmp, counts)
            for kind in ("sine", "random") for f in FREQUENCIES_HZ]
    return baseline, rows


def _dist_table(baseline: dict[str, Any], rows: list[dict[str, Any]], with_run_max: bool) -> str:
    """The sweep as a markdown table."""
    table = []
    for r in [baseline] + rows:
        row = [r["kind"], f3(r["frequency"]) if r["frequency"] else "-",
               yes_no(r["fell"]) + (f" ({r['fault']})" if r["fault"] and not r["fell"] else ""),
               f3(r.get("max_abs_beta_true")), f3(r.get("rms_alpha_true")), f3(r.get("rms_beta_true")),
               f3(r.get("rms_u"))]
        if with_run_max:
            row.append(f3(r["max_abs_beta_run"]))
        table.append(row)
    headers = ["disturbance", "f (Hz)", "fell", "max abs beta (rad)", "RMS alpha (rad)", "RMS beta (rad)", "RMS u (V)"]
    if with_run_max:
        headers.append("max abs beta, whole run, measured (rad)")
    return md_table(headers, table)


def _substep_table(a_rows: list[dict[str, Any]], b_rows: list[dict[str, Any]], s1: int, s2: int) -> str:
    """Relative change of each figure between two substep counts."""
    out = []
    for a, b in zip(a_rows, b_rows):
        rel = [abs(b[k] - a[k]) / abs(a[k]) if a.get(k) else 0.0 for k in ("max_abs_beta_true", "rms_alpha_true", "rms_u")]
        out.append([a["kind"], f3(a["frequency"]), pct(rel[0]), pct(rel[1]), pct(rel[2]),
                    "same" if a["fell"] == b["fell"] else "DIFFERENT"])
    return md_table(["disturbance", "f (Hz)", f"max abs beta, {s1} vs {s2} substeps", "RMS alpha", "RMS u", "fell"], out)


def run_disturbance(opts: Options) -> str:
    """The sweep over kinds and frequencies, with 2048-count and ideal encoders, substep checks, plot."""
    config = base_config(opts)
    s1, s2 = opts.substeps, 2 * opts.substeps
    with tempfile.TemporaryDirectory() as tmp:
        baseline, rows = disturbance_sweep(config, s1, tmp)
        fbase, frows = disturbance_sweep(config, s1, tmp, FINE_COUNTS)
        check = fcheck = []
        sens: list[dict[str, Any]] = []
        if opts.check_substeps:
            _, check = disturbance_sweep(config, s2, tmp)
            _, fcheck = disturbance_sweep(config, s2, tmp, FINE_COUNTS)
            sens = [disturbance_run(config, "sine", f, sub, tmp, FINE_COUNTS)
                    for f in (50.0, 200.0) for sub in (1, 2, 4, 10)]
    counts = sim_settings(config).encoder_counts_per_rev
    lines = [f"Command: `{SCRIPT} disturbance --substeps {s1}`. Config `config/paper-sim.yaml` without "
             f"reference steps, nonlinear plant, +/-{config.limits.voltage:g} V, {config.loop.rate_hz:g} Hz, "
             f"start {list(BALANCE_START)}, {DISTURBANCE_DURATION_S:g} s per run, {s1} RK4 substeps per period "
             f"(h = {1e3 * config.period_s / s1:g} ms; checked against {s2}). Disturbance added to the voltage "
             f"at the plant input: sine {SINE_AMPLITUDE_V:g} sin(2 pi f t) V; random uniform in "
             f"+/-{RANDOM_AMPLITUDE_V:g} V, a new value f times a second (sim seed {sim_settings(config).seed}). "
             f"Statistics over t >= {RECORD_FROM_S:g} s (the paper records from the 5th second on) of the true "
             f"plant state; RMS u is the controller's own voltage (the disturbance not included); `fell` is a "
             f"supervisor fall (|beta| > limits.pendulum_angle = {config.limits.pendulum_angle:g} rad) at any time.",
             "", f"**{counts}-count encoders (the rig's):**", "", _dist_table(baseline, rows, True), ""]
    lines += disturbance_verdicts(baseline, rows)
    lines += ["", f"The undisturbed row is not zero: with {counts}-count encoders the loop settles into a "
                  "quantisation limit cycle (arm wandering by about a hundredth of a radian, the pendulum within "
                  "about one count), which is the floor the high-frequency rows sit on. To see the disturbance's "
                  f"own effect, the same sweep with {FINE_COUNTS}-count ('ideal') encoders, where the undisturbed "
                  "loop settles to rest:", "", _dist_table(fbase, frows, False), ""]
    lines += disturbance_verdicts(fbase, frows, ratios=False)
    design = design_from_config(config)
    lin = []
    for r in (x for x in frows if x["kind"] == "sine"):
        m = linear_sine_response(design, r["frequency"], SINE_AMPLITUDE_V)
        lin.append([f3(r["frequency"]), f3(m["loop_alpha"], 3), f3(m["loop_beta"], 3),
                    f3(math.sqrt(2.0) * r["rms_alpha_true"], 3), f3(r["max_abs_beta_true"], 3),
                    f3(m["open_alpha"], 3), f3(m["open_beta"], 3)])
    lines += ["", "The sine rows against the linear model (amplitudes in rad). *Loop*: the sampled loop with the "
                  "project's discrete observer and K, the disturbance taken as held over each period (only below "
                  f"the {0.5 * config.loop.rate_hz:g} Hz Nyquist frequency). *Plant alone*: the continuous "
                  "linearised plant without feedback, i.e. its own low-pass. Simulated: sqrt(2) x RMS alpha and "
                  "max |beta|, ideal encoders, sampled at the loop's instants. Telemetry stores angles to 1e-6 rad, "
                  "and a 100 Hz or 200 Hz motion sampled at 200 Hz is seen at the same phase or two alternating "
                  "phases of every period, so the simulated figures above 50 Hz show the sampling, not the motion "
                  "between samples (whose size the plant-alone column gives).", "",
              md_table(["f (Hz)", "loop: alpha", "loop: beta", "sim: sqrt2 RMS alpha", "sim: max abs beta",
                        "plant alone: alpha", "plant alone: beta"], lin)]
    if opts.check_substeps:
        lines += ["", f"Substep check, {counts}-count encoders (the run-to-run differences here are mostly the "
                      "phase of the limit cycle, which any change of the integration shifts; the fall/no-fall "
                      "outcome is what must not change):", "", _substep_table(rows, check, s1, s2),
                  "", "Substep check, ideal encoders (the disturbance's own response; relative changes of figures "
                      "of a few 1e-6 rad are at the telemetry's resolution):", "",
                  _substep_table(frows, fcheck, s1, s2),
                  "", "Why the substeps matter: the plant sees the disturbance only at the RK4 stage times (every "
                      "h/2). At 1 substep the stage times of a 200 Hz sine are 2.5 ms apart and all fall on its "
                      "zero crossings (the plant gets no disturbance at all); at 50 Hz they are 8 points a period. "
                      "Sine rows with ideal encoders at coarser integration:", ""]
        srow = [[f3(r["frequency"]), r["substeps"], f3(r.get("max_abs_beta_true")), f3(r.get("rms_alpha_true")),
                 f3(r.get("rms_u"))]
                for r in sens + [r for r in frows + fcheck if r["kind"] == "sine" and r["frequency"] in (50.0, 200.0)]]
        srow.sort(key=lambda x: (float(x[0]), x[1]))
        lines.append(md_table(["sine f (Hz)", "substeps", "max abs beta (rad)", "RMS alpha (rad)", "RMS u (V)"], srow))
    if opts.plots:
        img = plot_disturbance(baseline, rows, fbase, frows, counts)
        if img:
            lines += ["", f"![disturbance sweep]({img})"]
    return "\n".join(lines)


def disturbance_verdicts(baseline: dict[str, Any], rows: list[dict[str, Any]], ratios: bool = True) -> list[str]:
    """Plain statements computed from the sweep: balanced or not, and the effect against frequency."""
    out = []
    falls = [r for r in rows if r["fell"] or r["fault"]]
    out.append(f"- Balanced (no fall, no fault) in {len(rows) - len(falls)} of {len(rows)} disturbed runs" +
               ("." if not falls else ": not in " + ", ".join(f"{r['kind']} {r['frequency']:g} Hz" for r in falls) + "."))
    for kind in ("sine", "random"):
        kr = [r for r in rows if r["kind"] == kind]
        if ratios:
            for key, label in (("rms_alpha_true", "RMS alpha"), ("max_abs_beta_true", "max abs beta"),
                               ("rms_u", "RMS u")):
                txt = ", ".join(f"{r['frequency']:g} Hz x{r[key] / baseline[key]:.2f}" for r in kr)
                out.append(f"- {kind}: {label} relative to the undisturbed run: {txt}.")
        else:
            one = kr[0]
            txt = ", ".join(f"{r['frequency']:g} Hz {r['rms_alpha_true'] / one['rms_alpha_true']:.2g}" for r in kr[1:])
            out.append(f"- {kind}: RMS alpha relative to the 1 Hz run: {txt}.")
            if kind == "random":
                fit = [r for r in kr if r["frequency"] >= 10.0]
                slope = np.polyfit(np.log([r["frequency"] for r in fit]), np.log([r["rms_alpha_true"] for r in fit]), 1)[0]
                out.append(f"- random: least-squares fit over 10-200 Hz: RMS alpha proportional to f^{slope:.2f}.")
    return out


def plot_disturbance(baseline: dict[str, Any], rows: list[dict[str, Any]], fbase: dict[str, Any],
                     frows: list[dict[str, Any]], counts: int) -> Optional[str]:
    """max |beta|, RMS alpha and RMS u against frequency, log-log; returns the docs-relative path."""
    plt = _plt()
    if plt is None:
        return None
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.4))
    for ax, key, label in zip(axes, ("max_abs_beta_true", "rms_alpha_true", "rms_u"),
                              ("max |beta| (rad), t >= 5 s", "RMS alpha (rad), t >= 5 s", "RMS u (V), t >= 5 s")):
        for rs, base, ls, enc in ((rows, baseline, "-", f"{counts} counts"), (frows, fbase, ":", "ideal encoders")):
            for kind, marker, color in (("sine", "o", "tab:blue"), ("random", "s", "tab:orange")):
                kr = [r for r in rs if r["kind"] == kind]
                amp = SINE_AMPLITUDE_V if kind == "sine" else RANDOM_AMPLITUDE_V
                name = f"sine {amp:g} V" if kind == "sine" else f"random +/-{amp:g} V"
                ax.plot([r["frequency"] for r in kr], [max(r[key], 1e-7) for r in kr], marker + ls, color=color,
                        label=f"{name}, {enc}")
            if base[key] > 1e-7:
                ax.axhline(base[key], color="k", ls="--" if ls == "-" else ":", lw=1,
                           label=f"no disturbance, {enc}")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("disturbance frequency (Hz)")
        ax.set_ylabel(label)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle("Balancing under a voltage disturbance at the plant input (60 s runs, nonlinear plant)")
    fig.tight_layout()
    return _save(fig, "disturbance-sweep.png")


def _save(fig: Any, name: str) -> str:
    """Save a figure under docs/img and return its path relative to docs/."""
    plt = _plt()
    out = DOCS / "img" / name
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return f"img/{name}"


# ----- b. tracking limit (Section 4.2.3) ---------------------------------------------------------
@dataclass
class Criterion:
    """What counts as tracking a step: no fall at this pendulum threshold, and settled at the target."""

    name: str
    pendulum_angle: float
    arm_angle: float


def step_run(config: Config, amplitude: float, substeps: int, crit: Criterion,
             telemetry_path: Optional[str] = None) -> dict[str, Any]:
    """One single step of `amplitude` from exact rest, judged by `crit`."""
    cfg = with_limits(with_steps(with_sim(config, substeps=substeps), [(STEP_AT_S, amplitude)]),
                      pendulum_angle=crit.pendulum_angle, arm_angle=crit.arm_angle)
    res = run_simulation(cfg, duration=STEP_AT_S + STEP_WINDOW_S, initial_state=(0.0, 0.0, 0.0, 0.0),
                         telemetry_path=telemetry_path)
    st = res["steps"][0]
    tracked = (not res["fell"]) and res["fault"] is None and st["settling_s"] is not None
    under = st["undershoot"]
    return {"amplitude": amplitude, "tracked": tracked, "fell": res["fell"], "fault": res["fault"],
            "undershoot": under, "undershoot_rad": under * amplitude if under is not None else None,
            "overshoot": st["overshoot"], "settling_s": st["settling_s"], "max_abs_beta": res["max_abs_beta"],
            "max_abs_u": res["max_abs_u"], "saturated_fraction": res["saturated_fraction"]}


def tracking_sweep(config: Config, substeps: int, crit: Criterion, coarse: float = 0.05, fine: float = 0.01, start: float = 0.2, beyond: float = 0.5,
                   cap: float = 8.0) -> dict[str, Any]:
    """Coarse grid from `start` until `beyond` rad past the first failure, then a `fine` grid below it."""
    coarse_rows: list[dict[str, Any]] = []
    first_fail: Optional[float] = None
    i = 0
    while True:
        a = round(start + coarse * i, 6)
        if a > cap or (first_fail is not None and a > first_fail + beyond + 1e-9):
            break
        row = step_run(config, a, substeps, crit)
        coarse_rows.append(row)
        if not row["tracked"] and first_fail is None:
            first_fail = a
        i += 1
    fine_rows: list[dict[str, Any]] = []
    if first_fail is not None and first_fail > start:
        lo = round(first_fail - coarse, 6)
        n = int(round(coarse / fine))
        for k in range(1, n):
            fine_rows.append(step_run(config, round(lo + k * fine, 6), substeps, crit))
    rows = sorted(coarse_rows + fine_rows, key=lambda r: r["amplitude"])
    limit = None
    for r in rows:
        if not r["tracked"]:
            break
        limit = r["amplitude"]
    later_pass = [r["amplitude"] for r in rows if r["tracked"] and limit is not None and r["amplitude"] > limit]
    return {"criterion": crit, "coarse": coarse_rows, "fine": fine_rows, "rows": rows, "limit": limit,
            "first_fail": next((r for r in rows if not r["tracked"]), None), "later_pass": later_pass,
            "capped": first_fail is None}


def run_tracking(opts: Options) -> tuple[str, str]:
    """Tracking-limit sweeps: the config's fall threshold, the physical pi/2 criterion, the config as shipped."""
    config = base_config(opts)
    free_arm = 50.0
    s1, s2 = opts.substeps, 2 * opts.substeps
    lim = config.limits
    crits = [Criterion(f"no fall at limits.pendulum_angle = {lim.pendulum_angle:g} rad", lim.pendulum_angle, free_arm),
             Criterion("pendulum never past pi/2", math.pi / 2, free_arm),
             Criterion(f"config as shipped (also limits.arm_angle = {lim.arm_angle:g} rad)", lim.pendulum_angle,
                       lim.arm_angle)]
    sweeps = [tracking_sweep(config, s1, c) for c in crits]
    head = [f"Command: `{SCRIPT} tracking --substeps {s1}`. Config `config/paper-sim.yaml`, nonlinear "
            f"plant, +/-{lim.voltage:g} V saturation, {config.loop.rate_hz:g} Hz, "
            f"{sim_settings(config).encoder_counts_per_rev}-count encoders, {s1} substeps; one step of the "
            f"given amplitude at t = {STEP_AT_S:g} s after engaging from exact rest [0, 0, 0, 0], "
            f"{STEP_WINDOW_S:g} s to settle. Criteria 1 and 2 raise limits.arm_angle to {free_arm:g} rad so that "
            f"the arm travel limit never decides; criterion 2 sets limits.pendulum_angle = pi/2 so the supervisor "
            f"only cuts the motor once the pendulum is past horizontal. *Tracked* = no fall or fault, and alpha "
            f"settled within 0.02 rad of the target before the end of the run. Grid: every 0.05 rad from 0.2 rad "
            f"to 0.5 rad past the first failure, then every 0.01 rad inside the failing 0.05 rad interval. "
            f"Undershoot = largest move against the step direction (measured alpha; `simulate --json` "
            f"steps[].undershoot), in rad and as % of the amplitude. Steps are positive; the plant is symmetric.", ""]
    summary = []
    for j, sw in enumerate(sweeps, 1):
        c = sw["criterion"]
        limit = sw["limit"]
        at_lim = next((r for r in sw["rows"] if r["amplitude"] == limit), None)
        ff = sw["first_fail"]
        if sw["capped"]:
            summary.append(f"{j}. **{c.name}**: every amplitude up to the cap tracked.")
            continue
        txt = (f"{j}. **{c.name}**: largest step tracked **{f3(limit)} rad**" if limit is not None
               else f"{j}. **{c.name}**: even {f3(sw['rows'][0]['amplitude'])} rad fails")
        if at_lim is not None:
            txt += (f"; reverse undershoot there {f3(at_lim['undershoot_rad'], 3)} rad "
                    f"({pct(at_lim['undershoot'])}), max |beta| {f3(at_lim['max_abs_beta'], 3)} rad, "
                    f"max |u| {f3(at_lim['max_abs_u'], 3)} V, saturated {pct(at_lim['saturated_fraction'])} of ticks")
        if ff is not None:
            txt += f"; {f3(ff['amplitude'])} rad fails ({_why(ff)})"
        if sw["later_pass"]:
            txt += ". Not monotonic: larger amplitudes tracked again at " + ", ".join(f3(a) for a in sw["later_pass"])
        summary.append(txt + ".")
    summary.append(f"- Paper (hardware, QNET 2.0): limit {PAPER_TRACKING_LIMIT_RAD:g} rad, reverse overshoot "
                   f"at the limit about {PAPER_UNDERSHOOT_AT_LIMIT_RAD:g} rad, i.e. "
                   f"{pct(PAPER_UNDERSHOOT_AT_LIMIT_RAD / PAPER_TRACKING_LIMIT_RAD)} of the step.")
    if sweeps[0]["limit"] is not None:
        summary.append(f"- Simulated limit (criterion 1) / paper's hardware limit: "
                       f"x{sweeps[0]['limit'] / PAPER_TRACKING_LIMIT_RAD:.2f}.")
    paper_row = next((r for r in sweeps[0]["rows"] if abs(r["amplitude"] - PAPER_TRACKING_LIMIT_RAD) < 1e-9), None)
    if paper_row is not None:
        summary.append(f"- Simulation at {PAPER_TRACKING_LIMIT_RAD:g} rad: "
                       f"{'tracked' if paper_row['tracked'] else 'not tracked'}, undershoot "
                       f"{f3(paper_row['undershoot_rad'], 3)} rad ({pct(paper_row['undershoot'])}), max |beta| "
                       f"{f3(paper_row['max_abs_beta'], 3)} rad, max |u| {f3(paper_row['max_abs_u'], 3)} V.")
    near = [r for r in sweeps[0]["rows"] if r["tracked"] and r["undershoot_rad"] is not None
            and r["undershoot_rad"] >= PAPER_UNDERSHOOT_AT_LIMIT_RAD]
    if near:
        summary.append(f"- The simulated undershoot first reaches {PAPER_UNDERSHOOT_AT_LIMIT_RAD:g} rad at a "
                       f"{f3(near[0]['amplitude'])} rad step ({pct(near[0]['undershoot'])}).")
    if opts.check_substeps:
        for sw in sweeps:
            probe = [r for r in sw["rows"] if sw["limit"] is not None and
                     (r["amplitude"] == sw["limit"] or r is sw["first_fail"])]
            again = [step_run(config, r["amplitude"], s2, sw["criterion"]) for r in probe]
            same = all(x["tracked"] == y["tracked"] for x, y in zip(probe, again))
            summary.append(f"- Substep check ({sw['criterion'].name}): at {s2} substeps the amplitudes "
                           f"{', '.join(f3(r['amplitude']) for r in probe)} give "
                           f"{'the same' if same else 'DIFFERENT'} outcomes (undershoot "
                           + ", ".join(f"{f3(x['undershoot_rad'], 3)} rad" for x in again) + ").")
    by_amp: dict[float, list[Optional[dict[str, Any]]]] = {}
    for j, sw in enumerate(sweeps):
        for r in sw["rows"]:
            by_amp.setdefault(r["amplitude"], [None] * len(sweeps))[j] = r

    def table(amps: list[float]) -> str:
        rows = []
        for a in amps:
            rs = by_amp[a]
            r = next(x for x in rs if x is not None)
            rows.append([f3(a)] + ["-" if x is None else yes_no(x["tracked"]) for x in rs] +
                        [f3(r["undershoot_rad"], 3), pct(r["undershoot"]),
                         pct(r["overshoot"]) if r["tracked"] else "-",
                         f3(r["max_abs_beta"], 3) if r["tracked"] else _why(r), f3(r["max_abs_u"], 3),
                         pct(r["saturated_fraction"]), f3(r["settling_s"], 3)])
        return md_table(["step (rad)"] + [f"tracked ({j})" for j in range(1, len(sweeps) + 1)] +
                        ["undershoot (rad)", "undershoot (%)", "overshoot (%)", "max abs beta (rad)", "max abs u (V)",
                         "saturated", "settling (s)"], rows)

    note = ["", "Undershoot, overshoot, max |beta|, max |u| and settling are from the first criterion's run where "
                "it exists (the runs are identical until a limit is hit). A failed run's max |beta| is shown as "
                "its reason (after a fall the motor is cut and the pendulum hangs down, |beta| near pi) and its "
                "overshoot as a dash; its undershoot may include arm motion after the motor was cut."]
    all_amps = sorted(by_amp)
    first_fail = min((sw["first_fail"]["amplitude"] for sw in sweeps if sw["first_fail"]), default=math.inf)
    short = [a for a in all_amps if abs(a * 5 - round(a * 5)) < 1e-9 or abs(a - PAPER_TRACKING_LIMIT_RAD) < 1e-9
             or a >= first_fail - 0.1 - 1e-9]
    plots: list[str] = []
    if opts.plots:
        plots = [f"![{n}]({p})" for n, p in zip(("tracking limit", "steps near the limit"),
                                                 plot_tracking(config, sweeps, s1) or [])]
    full = "\n".join(head + summary + ["", "Every amplitude run:", "", table(all_amps)] + note +
                     [x for p in plots for x in ("", p)])
    brief = "\n".join(head + summary + ["", "Amplitudes every 0.2 rad, 1.4 rad and the last 0.1 rad before the first "
                                              "failure onwards (every run: experiments-results.md):", "",
                                        table(short)] + note + [x for p in plots for x in ("", p)])
    return full, brief


def _why(r: dict[str, Any]) -> str:
    """Why a step run was not tracked."""
    if r["fell"]:
        return "fell"
    if r["fault"]:
        return r["fault"].split(":")[0]
    return "not settled"


def plot_tracking(config: Config, sweeps: list[dict[str, Any]], substeps: int) -> Optional[list[str]]:
    """Undershoot and max |beta| against amplitude, and alpha/beta of steps near the limits."""
    plt = _plt()
    if plt is None:
        return None
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2))
    for sw, style in zip(sweeps, ("o-", "x--", "+:")):
        rows = sw["rows"]
        ok = [r for r in rows if r["tracked"]]
        bad = [r for r in rows if not r["tracked"]]
        axes[0].plot([r["amplitude"] for r in ok], [r["undershoot_rad"] for r in ok], style, ms=3,
                     label=sw["criterion"].name)
        axes[1].plot([r["amplitude"] for r in ok], [r["max_abs_beta"] for r in ok], style, ms=3,
                     label=f"tracked ({sw['criterion'].name})")
        axes[1].plot([r["amplitude"] for r in bad], [r["max_abs_beta"] for r in bad], "r" + style[0], ms=4,
                     label=f"not tracked ({sw['criterion'].name})")
        if sw["limit"] is not None:
            for ax in axes:
                ax.axvline(sw["limit"], color="tab:green", lw=1, ls=style[1:] or "-",
                           label=f"tracking limit {sw['limit']:g} rad ({sw['criterion'].name})")
    for ax in axes:
        ax.axvline(PAPER_TRACKING_LIMIT_RAD, color="k", lw=1, ls=":", label="paper hardware limit 1.4 rad")
        ax.set_xlabel("step amplitude (rad)")
        ax.grid(True, alpha=0.3)
    axes[0].axhline(PAPER_UNDERSHOOT_AT_LIMIT_RAD, color="gray", lw=1, ls=":", label="paper: 0.3 rad at the limit")
    axes[0].set_ylabel("reverse undershoot (rad), tracked steps")
    axes[1].axhline(config.limits.pendulum_angle, color="gray", lw=1, ls="--",
                    label=f"limits.pendulum_angle {config.limits.pendulum_angle:g} rad")
    axes[1].axhline(math.pi / 2, color="gray", lw=1, ls="-.", label="pi/2")
    axes[1].set_ylabel("max |beta| (rad); red: not tracked")
    axes[0].legend(fontsize=7)
    axes[1].legend(fontsize=7)
    fig.suptitle("Single-step tracking on the nonlinear plant (+/-10 V, 200 Hz, 2048 counts); green: limits")
    fig.tight_layout()
    first = _save(fig, "tracking-limit.png")

    crit = sweeps[1]["criterion"]
    amps = sorted({PAPER_TRACKING_LIMIT_RAD} | {a for a in (sweeps[0]["limit"], sweeps[1]["limit"]) if a} |
                  ({sweeps[1]["first_fail"]["amplitude"]} if sweeps[1]["first_fail"] else set()))
    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    with tempfile.TemporaryDirectory() as tmp:
        for a in amps:
            path = _tmp_csv(tmp, f"step-{a}")
            step_run(config, a, substeps, crit, telemetry_path=path)
            d = read_telemetry(path)
            t = np.asarray(d["t"])
            axes[0].plot(t, d["alpha_true"], lw=1, label=f"step {a:g} rad")
            axes[1].plot(t, d["beta_true"], lw=1)
            axes[2].plot(t, d["u"], lw=0.8)
    axes[0].set_ylabel("alpha (rad)")
    axes[1].set_ylabel("beta (rad)")
    axes[2].set_ylabel("u (V)")
    axes[2].set_xlabel("t (s)")
    axes[0].legend(fontsize=8)
    for ax in axes:
        ax.grid(True, alpha=0.3)
    axes[1].axhline(math.pi / 2, color="gray", lw=1, ls="-.")
    axes[1].axhline(-math.pi / 2, color="gray", lw=1, ls="-.")
    fig.suptitle("Steps near the limits (true state; supervisor threshold pi/2)")
    fig.tight_layout()
    return [first, _save(fig, "tracking-steps.png")]


# ----- the Section 4.2.3 schedule -------------------------------------------------------------------
def run_schedule(opts: Options) -> str:
    """config/paper-experiment.yaml as `rip-daemon simulate --duration 40` runs it, plus a substep check."""
    config = load_config(EXPERIMENT_CONFIG)
    duration = 40.0
    sub = sim_settings(config).substeps
    with tempfile.TemporaryDirectory() as tmp:
        csv_path = _tmp_csv(tmp, "schedule")
        res = run_simulation(config, duration=duration, telemetry_path=csv_path)
        img = None
        if opts.plots and _plt() is not None:
            from rip_daemon.reports.plot import plot_run
            out = DOCS / "img" / "experiment-schedule.png"
            out.parent.mkdir(parents=True, exist_ok=True)
            plot_run(csv_path, str(out), config)
            img = "img/experiment-schedule.png"
    checks = []
    fine_enc = []
    if opts.check_substeps:
        for s in sorted({2 * sub, opts.substeps, 2 * opts.substeps} - {sub}):
            checks.append((s, run_simulation(with_sim(config, substeps=s), duration=duration)))
        for s in (sub, 2 * sub):
            fine_enc.append((s, run_simulation(with_sim(config, substeps=s, encoder_counts_per_rev=FINE_COUNTS),
                                               duration=duration)))
    lines = [f"Command: `{SCRIPT} experiment-schedule` (the same numbers: `rip-daemon simulate --config "
             f"config/paper-experiment.yaml --duration 40 --json`). r(t) = pi/4 [e(t-5) - e(t-15)] - pi/3 e(t-25) "
             f"+ 4 pi/9 e(t-35) on [0, 40] s, nonlinear plant, {sub} substeps (the config's), initial state "
             f"{list(sim_settings(config).initial_state)}.", "",
             f"fell: {yes_no(res['fell'])}; fault: {res['fault'] or 'none'}; max |beta| {f3(res['max_abs_beta'], 3)} rad; "
             f"max |u| {f3(res['max_abs_u'], 3)} V; saturated {pct(res['saturated_fraction'])} of ticks.", ""]
    table = []
    for s in res["steps"]:
        amp = s["amplitude"]
        under = s["undershoot"]
        table.append([f3(s["at"]), f3(amp), yes_no(s["reached"]), f3(under * abs(amp) if under is not None else None, 3),
                      pct(under), pct(s["overshoot"]), f3(s["settling_s"], 3), f3(s["max_abs_beta"], 3)])
    lines.append(md_table(["at (s)", "step (rad)", "reached", "undershoot (rad)", "undershoot (%)", "overshoot (%)",
                           "settling to 0.02 rad (s)", "max abs beta (rad)"], table))
    for s, r in checks:
        diffs = [abs(a["undershoot"] - b["undershoot"]) * abs(a["amplitude"])
                 for a, b in zip(res["steps"], r["steps"]) if a["undershoot"] is not None and b["undershoot"] is not None]
        lines.append("")
        lines.append(f"Substep check at {s} substeps: fell {yes_no(r['fell'])}, max |beta| {f3(r['max_abs_beta'], 3)} rad, "
                     f"largest change of an undershoot {f3(max(diffs) if diffs else None, 3)} rad.")
    if checks:
        lines += ["", "The changes with the substeps are not integration error: with 2048 counts the closed loop "
                      "sits in a quantisation limit cycle (the arm wanders by about a hundredth of a radian, the "
                      "pendulum within about one count), and the undershoot depends on where in that cycle the "
                      f"step arrives. With {FINE_COUNTS}-count encoders (the same runs otherwise):"]
        for s, r in fine_enc:
            lines.append(f"- {s} substeps: undershoot " + ", ".join(
                f"{f3(x['undershoot'] * abs(x['amplitude']), 4)} rad ({pct(x['undershoot'])})" for x in r["steps"]) + ".")
    if img:
        lines += ["", f"![Section 4.2.3 schedule]({img})"]
    return "\n".join(lines)


# ----- c. observer vs differentiation ---------------------------------------------------------------
def estimator_factories(config: Config) -> list[tuple[str, ControllerFactory, Callable[[Config], Config]]]:
    """(label, controller factory, config tweak) of each estimator compared."""
    same: Callable[[Config], Config] = lambda c: c  # noqa: E731
    design = design_from_config(config)
    slow = min(abs(complex(p).real) for p in design.observer_poles) / (2.0 * math.pi)
    out: list[tuple[str, ControllerFactory, Callable[[Config], Config]]] = [
        (f"(a) reduced-order observer ({getattr(design, 'discretisation', 'zoh')} discretisation)",
         ObserverLqrController, same)]
    observer_cfg = type(config.controller.observer)
    if "discretisation" in {f.name for f in dataclasses.fields(observer_cfg)}:
        other = "zoh" if config.controller.observer.discretisation == "exact" else "exact"

        def tweak(c: Config, other: str = other) -> Config:
            return dataclasses.replace(c, controller=dataclasses.replace(
                c.controller, observer=dataclasses.replace(c.controller.observer, discretisation=other)))
        out.append((f"(a') reduced-order observer ({other} discretisation)", ObserverLqrController, tweak))
    out += [
        ("(b) backward difference", BackwardDifferenceLqrController, same),
        ("(c) backward difference + 50 Hz low-pass (matched pole)",
         lambda d, v: FilteredDifferenceLqrController(d, v, 50.0, "matched"), same),
        ("(c') backward difference + 50 Hz low-pass (Tustin, prewarped)",
         lambda d, v: FilteredDifferenceLqrController(d, v, 50.0, "tustin"), same),
        (f"(d) backward difference + {slow:.2f} Hz low-pass (the observer's slower pole; matched)",
         lambda d, v, f=slow: FilteredDifferenceLqrController(d, v, f, "matched"), same),
    ]
    return out


def observer_config(opts: Options, noise: float) -> Config:
    """paper-sim.yaml with two reference steps and Gaussian sensor noise `noise` rad."""
    return with_steps(with_sim(base_config(opts), noise_std=noise, seed=NOISE_SEED), OBSERVER_STEPS)


def observer_run(config: Config, factory: ControllerFactory, tmpdir: str, name: str) -> dict[str, Any]:
    """One run of an estimator through the loop with its velocity-error statistics."""
    path = _tmp_csv(tmpdir, name)
    res = run_with_controller(config, factory, duration=OBSERVER_DURATION_S, initial_state=BALANCE_START,
                              telemetry_path=path)
    stats = telemetry_stats(path, ERROR_FROM_S)
    return {"fell": res["fell"], "fault": res["fault"], "max_abs_beta": res["max_abs_beta"],
            "saturated_fraction": res["saturated_fraction"], "csv": path, **stats}


def run_observer(opts: Options) -> str:
    """Velocity-estimate errors and closed-loop figures of each estimator at each noise level."""
    base = observer_config(opts, PRIMARY_NOISE_RAD)
    q = 2.0 * math.pi / sim_settings(base).encoder_counts_per_rev
    ests = estimator_factories(base)
    results: dict[float, list[dict[str, Any]]] = {}
    plot_data: dict[str, dict[str, list]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for noise in NOISE_LEVELS_RAD:
            results[noise] = []
            for i, (label, factory, tweak) in enumerate(ests):
                r = observer_run(tweak(observer_config(opts, noise)), factory, tmp, f"obs-{noise}-{i}")
                r["label"] = label
                results[noise].append(r)
                if noise == PRIMARY_NOISE_RAD and opts.plots:
                    plot_data[label] = read_telemetry(r["csv"])
        check = []
        if opts.check_substeps:
            cfg2 = with_sim(observer_config(opts, PRIMARY_NOISE_RAD), substeps=2 * opts.substeps)
            for i, (_label, factory, tweak) in enumerate(ests):
                check.append(observer_run(tweak(cfg2), factory, tmp, f"obs2-{i}"))
    steps = " and ".join(f"{a:+.4f} rad at {t:g} s" for t, a in OBSERVER_STEPS)
    lines = [f"Command: `{SCRIPT} observer --substeps {opts.substeps}`. Config `config/paper-sim.yaml` with "
             f"the reference steps {steps}, run for {OBSERVER_DURATION_S:g} s from {list(BALANCE_START)}, nonlinear "
             f"plant, {sim_settings(base).encoder_counts_per_rev}-count encoders (one count = {q * 1e3:.3f} mrad, "
             f"quantisation error std {q / math.sqrt(12) * 1e3:.3f} mrad), Gaussian noise of std sigma added to "
             f"both angle readings (sim seed {NOISE_SEED}: every estimator sees the same noise sequence), "
             f"{opts.substeps} substeps. Each estimator is a controller class with the loop's interface "
             f"(docs/tools/estimators.py) run by `run_simulation(controller_factory=...)`; all use the same K and "
             f"saturation, and the loop resets each at its first reading (zero velocity). Velocity errors are "
             f"estimate minus the simulator's true velocity at the sampling instant, over t >= "
             f"{ERROR_FROM_S:g} s while balancing; RMS u over the same span; max |beta| over the whole run "
             f"(measured, as `simulate --json`).",
             "", "Low-pass discretisation: *matched pole* v[k] = a v[k-1] + (1-a) d[k], a = exp(-2 pi fc T) "
             "(exact solution of the filter ODE when its input is held at the backward difference d[k], which "
             "is the mean slope over the last period); *Tustin* prewarped at fc (at fc = 50 Hz and T = 5 ms "
             "this is exactly the two-tap average of consecutive differences, (y[k] - y[k-2]) / 2T)."]
    for noise in NOISE_LEVELS_RAD:
        rs = results[noise]
        true_ad = rs[0]["rms_alpha_dot_true"]
        true_bd = rs[0]["rms_beta_dot_true"]
        lines += ["", f"**sigma = {noise * 1e3:g} mrad**" + (" (the main case)" if noise == PRIMARY_NOISE_RAD else "") +
                  f"; RMS of the true velocities with the observer in the loop: alpha_dot {f3(true_ad, 3)} rad/s, "
                  f"beta_dot {f3(true_bd, 3)} rad/s.", ""]
        table = [[r["label"], f3(r["rms_alpha_dot_err"], 3), f3(r["rms_beta_dot_err"], 3),
                  yes_no(r["fell"]) + (f" ({r['fault']})" if r["fault"] and not r["fell"] else ""),
                  f3(r["max_abs_beta"], 3), f3(r["rms_u"], 3), pct(r["saturated_fraction"])] for r in rs]
        lines.append(md_table(["estimator", "RMS error alpha_dot (rad/s)", "RMS error beta_dot (rad/s)", "fell",
                               "max abs beta (rad)", "RMS u (V)", "saturated"], table))
    prim = results[PRIMARY_NOISE_RAD]
    obs, bd = prim[0], next(r for r in prim if r["label"].startswith("(b)"))
    lines += ["", f"- At sigma = {PRIMARY_NOISE_RAD * 1e3:g} mrad the observer's beta_dot error is "
                  f"{bd['rms_beta_dot_err'] / obs['rms_beta_dot_err']:.1f} times smaller than the backward "
                  f"difference's, its alpha_dot error {bd['rms_alpha_dot_err'] / obs['rms_alpha_dot_err']:.1f} times "
                  f"smaller; RMS u {f3(obs['rms_u'], 3)} V against {f3(bd['rms_u'], 3)} V."]
    if check:
        worst = max(max(abs(a[k] - b[k]) / a[k] for k in ("rms_alpha_dot_err", "rms_beta_dot_err", "rms_u"))
                    for a, b in zip(prim, check))
        lines.append(f"- Substep check: at {2 * opts.substeps} substeps the sigma = {PRIMARY_NOISE_RAD * 1e3:g} mrad "
                     f"figures change by at most {pct(worst)}.")
    if opts.plots and plot_data:
        img = plot_observer(plot_data)
        if img:
            lines += ["", f"![velocity estimates]({img})"]
    return "\n".join(lines)


def plot_observer(data: dict[str, dict[str, list]]) -> Optional[str]:
    """The velocity estimates against the truth around the first reference step."""
    plt = _plt()
    if plt is None:
        return None
    t0, t1 = OBSERVER_STEPS[0][0] - 0.2, OBSERVER_STEPS[0][0] + 1.5
    fig, axes = plt.subplots(3, 1, figsize=(10, 9), sharex=True)
    first = next(iter(data.values()))
    t = np.asarray(first["t"])
    m = (t >= t0) & (t <= t1)
    axes[0].plot(t[m], np.asarray(first["alpha_dot_true"])[m], "k", lw=2, label="true")
    axes[1].plot(t[m], np.asarray(first["beta_dot_true"])[m], "k", lw=2, label="true")
    for label, d in data.items():
        short = label.split(" (the")[0]
        tt = np.asarray(d["t"])
        mm = (tt >= t0) & (tt <= t1)
        axes[0].plot(tt[mm], np.asarray(d["alpha_dot_hat"])[mm], lw=0.9, label=short)
        axes[1].plot(tt[mm], np.asarray(d["beta_dot_hat"])[mm], lw=0.9, label=short)
        axes[2].plot(tt[mm], np.asarray(d["u"])[mm], lw=0.9, label=short)
    axes[0].set_ylabel("alpha_dot (rad/s)")
    axes[1].set_ylabel("beta_dot (rad/s)")
    axes[2].set_ylabel("u (V)")
    axes[2].set_xlabel("t (s)")
    axes[0].legend(fontsize=7, ncol=2)
    for ax in axes:
        ax.grid(True, alpha=0.3)
    fig.suptitle(f"Velocity estimates around the first step, sigma = {PRIMARY_NOISE_RAD * 1e3:g} mrad "
                 "(each estimator in its own closed loop)")
    fig.tight_layout()
    return _save(fig, "observer-vs-differentiation.png")


# ----- command line ---------------------------------------------------------------------------------
SECTIONS: dict[str, tuple[str, Callable[[Options], Any]]] = {
    "disturbance": ("Disturbance sweep (paper Section 4.2.2)", run_disturbance),
    "tracking": ("Tracking limit (paper Section 4.2.3)", run_tracking),
    "experiment-schedule": ("The Section 4.2.3 experiment schedule", run_schedule),
    "observer": ("Observer vs differentiation", run_observer),
}

RESULTS_HEADER = ("# Experiment results (generated)\n\n"
                  "Generated by `python docs/tools/experiments.py`; do not edit by hand: rerun the command "
                  "named in each section. The discussion is in [experiments.md](experiments.md).\n")


def emit(name: str, opts: Options) -> str:
    """Run one section, write its block into the results and narrative files, return its markdown."""
    title, fn = SECTIONS[name]
    started = time.perf_counter()
    out = fn(opts)
    full, short = out if isinstance(out, tuple) else (out, out)
    stamp = f"_{provenance()}; {time.perf_counter() - started:.0f} s wall._"
    body = f"## {title}\n\n{stamp}\n\n{full}\n"
    if opts.write:
        update_block(RESULTS_MD, name, body, create_header=RESULTS_HEADER)
        update_block(NARRATIVE_MD, name, f"{stamp}\n\n{short}\n")  # the narrative has its own heading
    return body


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Parse the subcommand and run it; the markdown goes to stdout."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("command", choices=list(SECTIONS) + ["all"])
    p.add_argument("--substeps", type=int, default=DEFAULT_SUBSTEPS,
                   help=f"RK4 substeps per loop period (default {DEFAULT_SUBSTEPS}; the check runs twice as many)")
    p.add_argument("--no-substep-check", action="store_true", help="skip the runs at doubled substeps")
    p.add_argument("--no-plots", action="store_true", help="do not draw docs/img/*.png")
    p.add_argument("--no-write", action="store_true", help="only print the markdown")
    args = p.parse_args(argv)
    if args.substeps < 1:
        p.error("--substeps must be at least 1")
    opts = Options(substeps=args.substeps, check_substeps=not args.no_substep_check, plots=not args.no_plots,
                   write=not args.no_write)
    names = list(SECTIONS) if args.command == "all" else [args.command]
    for name in names:
        print(emit(name, opts), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
