"""`rip-daemon identify`: options, running the experiments (or reading recordings), the fit, and
what it prints and writes."""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from pathlib import Path
from typing import Any, Callable

from hal.errors import DriverIOError
from rip_daemon.errors import EXIT_FAULT, UsageError
from rip_daemon.interrupts import EXIT_INTERRUPTED, Interrupted, closing_said, interrupts_as_ctrl_c

RECORD_COLUMNS = ("t", "alpha", "beta", "u")
DISTURBANCE_POLE = -60.0  # 1/s: suggested with the feedforward (benchmarks/friction_compensation.py)


class IdentifyStopped(RuntimeError):
    """An experiment stopped on a safety limit after it had driven the motor (exit 4)."""


# said before the fit, which prints nothing for a minute or two (more when it starts again)
FITTING = "identify: fitting the model to the recording (a minute or two of CPU; --json's starts say how it went)"


def add_parser(sub: Any, positive_float: Callable[[str], float]) -> None:
    i = sub.add_parser("identify", help="measure the rig: experiments with the pendulum hanging, then a fit")
    i.add_argument("--config", required=True, help="the rig's config: its driver runs the experiments; its plant: "
                   "is the starting guess and gives the pendulum mass, Km and Rm, which are not fitted")
    i.add_argument("--record", metavar="OUT.csv", help="also write the experiments' recording (t, alpha, beta, u)")
    i.add_argument("--from", dest="sources", metavar="RUN.csv", nargs="+",
                   help="fit these recordings instead of running experiments (nothing is driven)")
    i.add_argument("--voltage", type=positive_float, default=3.0, help="the largest voltage the experiments may command, V (3)")
    i.add_argument("--arm-limit", type=positive_float, default=1.0,
                   help="rad either side of the start; beyond it the experiment stops at once at 0 V (1.0)")
    i.add_argument("--json", action="store_true", help="print plant, friction, amplifier, delay_ticks, compensation, "
                   "confidence, covariance, residual_rms, model_fits, segments, evaluations, starts "
                   "(docs/identification.md)")
    i.add_argument("-o", "--output", metavar="plant.yaml", help="write the plant: block and suggestions as YAML")
    i.add_argument("--png", metavar="FIT.png", help="draw measured against modelled (needs the `plot` extra)")


def run(args: argparse.Namespace, load_config: Callable[[str], Any]) -> int:
    config = load_config(args.config)
    from rip_daemon.reports.plot import pyplot, require_folder

    for option, path in (("-o", args.output), ("--png", args.png), ("--record", args.record)):
        require_folder(option, path)
    if args.png:
        pyplot("--png")  # refused now, not after the motor has been driven
    if args.sources:
        recordings = [read_recording(p) for p in args.sources]
    else:
        try:
            with interrupts_as_ctrl_c():   # SIGTERM, SIGHUP: the driver still closes at 0 V
                recordings = [record(config, args)]
        except IdentifyStopped as exc:
            print(f"rip-daemon: {exc}", file=sys.stderr)
            return EXIT_FAULT
        except Interrupted as exc:
            print(f"identify: interrupted; {exc}; nothing was fitted or written", file=sys.stderr)
            return EXIT_INTERRUPTED
        except KeyboardInterrupt:   # before the experiments started (opening) or after them (writing)
            print("identify: interrupted outside the experiments (the motor was not being driven); "
                  "nothing was fitted", file=sys.stderr)
            return EXIT_INTERRUPTED
    from rip_daemon.identify.fit import describe, fit  # scipy: after bad recordings are refused

    print(FITTING, file=sys.stderr)
    try:
        result = fit(recordings, config.plant, config.period_s)
    except ValueError as exc:
        raise UsageError(f"identify: {exc}") from None
    out = describe(result)
    if args.output:
        Path(args.output).write_text(plant_yaml(out, config.driver.kind))
    if args.png:
        from rip_daemon.identify.plot import draw_fit

        draw_fit(recordings, result, config.period_s, args.png)
    print(json.dumps(out, indent=2) if args.json else text(out))
    return 0


def record(config: Any, args: argparse.Namespace) -> list[tuple[float, float, float, float]]:
    """Run the experiments through the configured driver (the sim starts hanging, on its own clock)."""
    import dataclasses

    from hal import DriverContext, create_driver
    from rip_daemon.identify.experiment import ExperimentStopped, Plan, run_experiments
    from rip_daemon.run.clock import MonotonicClock, VirtualClock
    from rip_daemon.run.session import with_sim_driver

    settings = config.driver.settings
    realtime = True
    if config.driver.kind == "sim":
        settings = dataclasses.replace(with_sim_driver(config, initial_state=(0.0, math.pi, 0.0, 0.0)).driver.settings,
                                       faults=())
        realtime = settings.realtime
    clock = MonotonicClock() if realtime else VirtualClock()
    limit = min(args.voltage, config.limits.voltage)
    driver = create_driver(config.driver.kind, settings,
                           DriverContext(clock=clock.now, voltage_limit=limit, period_s=config.period_s))
    p, lim = config.plant, config.limits
    plan = Plan(voltage=limit, arm_limit=args.arm_limit, arm_angle=lim.arm_angle, max_jump=lim.max_jump,
                frozen_voltage=lim.frozen_voltage, frozen_time=lim.frozen_time,
                resonance_rad_s=math.sqrt(1.5 * p.gravity / p.pendulum_length))
    try:
        with closing_said(driver):   # Ctrl-C, SIGTERM, SIGHUP: `with driver` inside has closed it
            rows = run_experiments(driver, clock.sleep_until, clock.now, config.period_s, plan,
                                   on_phase=lambda name: print(f"identify: {name}", file=sys.stderr))
    except ExperimentStopped as exc:
        if args.record:
            write_recording(args.record, exc.rows)
        motor = ("the motor is at 0 V" if exc.confirmed_off
                 else "the device did not confirm 0 V: the motor may still be energised")
        closing = f"; closing the driver failed: {driver.close_error}" if driver.close_error else ""
        if exc.driver_failed or not exc.confirmed_off or closing:
            raise DriverIOError(f"identify stopped: {exc}; {motor}{closing}") from None
        if not exc.rows or all(r[3] == 0.0 for r in exc.rows):
            raise UsageError(f"identify: {exc}; nothing was driven") from None
        raise IdentifyStopped(f"identify stopped: {exc}; {motor}") from None
    if args.record:
        write_recording(args.record, rows)
    if driver.close_error:  # the experiments ran and are recorded; the device was not released cleanly
        raise DriverIOError(f"identify: closing the driver failed: {driver.close_error}")
    return rows


def write_recording(path: str, rows: list[tuple[float, float, float, float]]) -> None:
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(RECORD_COLUMNS)
        w.writerows(rows)


def read_recording(path: str) -> list[tuple[float, float, float, float]]:
    """A recording (or a telemetry CSV: the same four columns among others)."""
    try:
        with open(path, newline="") as fh:
            reader = csv.DictReader(fh)
            missing = [c for c in RECORD_COLUMNS if c not in (reader.fieldnames or [])]
            if missing:
                raise UsageError(f"{path}: not a recording (missing columns {', '.join(missing)})")
            rows = [tuple(float(r[c]) for c in RECORD_COLUMNS) for r in reader]
    except OSError as exc:
        raise UsageError(f"{path}: cannot read ({exc.strerror or exc})") from None
    except ValueError:
        raise UsageError(f"{path}: a value is not a number") from None
    if not all(math.isfinite(v) for row in rows for v in row):
        raise UsageError(f"{path}: holds NaN or infinite values (a recording with a missing voltage cannot be fitted)")
    off = sorted(abs(math.remainder(r[2] - math.pi, 2 * math.pi)) for r in rows)
    if off and off[len(off) // 2] > 0.5:
        raise UsageError(f"{path}: the pendulum was not hanging (median {off[len(off) // 2]:.2f} rad from it); "
                         "fit recordings of identify's experiments, not of balancing")
    return rows  # type: ignore[return-value]


def sim_twin(out: dict[str, Any]) -> dict[str, Any]:
    """`driver.sim` for a simulated twin of the identified rig: the plant with the motor's own torque
    constant (the one the gain is measured against) and the viscous term kept, and the rig's effects
    where the sim takes them (its delay in whole periods)."""
    p = dict(out["plant"])
    kt = out["gain_relative_to"]["torque_constant"]
    km_over_r = p["back_emf_constant"] / p["armature_resistance"]
    p["arm_friction"] = max(p["arm_friction"] + (p["torque_constant"] - kt) * km_over_r, 0.0)
    p["torque_constant"] = kt
    return {"plant": p, "friction": out["friction"], "amplifier": out["amplifier"],
            "delay_ticks": int(round(out["delay_ticks"]))}


def plant_yaml(out: dict[str, Any], driver_kind: str = "sim") -> str:
    """The plant: block and the sim/compensation suggestions, ready to paste."""
    import yaml

    held = out["residual_rms"]["held_out"]
    held_text = f"{held:.2g} rad on held-out data" if held is not None else "no held-out data (record longer)"
    fits = out["model_fits"]
    text = (f"# identified by rip-daemon identify; residual RMS {held_text}\n"
            f"# model_fits: {str(fits['value']).lower()} ({fits['reason']})\n"
            f"# given, not fitted: {', '.join(out['given'])}\n"
            "# torque_constant is the torque per commanded volt (the amplifier's gain times the motor's):\n"
            "# what the design needs\n")
    text += yaml.safe_dump({"plant": out["plant"]}, sort_keys=False)
    comp = out["compensation"]
    if comp["deadband"] or comp["coulomb"]:
        text += ("# the feedforward against what was found, and the observer of what it leaves (-60 1/s held\n"
                 "# the simulated rig; slower if its estimate is noisy on yours): docs/design.md\n")
        text += yaml.safe_dump({"controller": {"compensation": {**comp, "disturbance_pole": DISTURBANCE_POLE}}},
                               sort_keys=False)
    else:
        text += "# no deadband or arm Coulomb friction found: no controller.compensation needed\n"
    gain = out["amplifier"]["gain"]
    if driver_kind == "qnet":
        text += (f"# the amplifier's gain is {gain:.3g} x what driver.qnet.amplifier_gain says (against the\n"
                 "# config's torque_constant): multiply amplifier_gain by it if the motor's data sheet is right\n")
    text += (f"# for a simulated twin of this rig (a config with driver.kind: sim), not for the real\n"
             f"# driver's section; the delay measured {out['delay_ticks']:.2f} periods (the sim takes whole ones):\n")
    return text + yaml.safe_dump({"driver": {"sim": sim_twin(out)}}, sort_keys=False)


def text(out: dict[str, Any]) -> str:
    lines = ["identified (95 % intervals, a delete-one-segment jackknife: see docs/identification.md):"]
    for name, value in out["plant"].items():
        if name in out["confidence"]:
            lo, hi = out["confidence"][name]
            lines.append(f"  {name:22s} {value:.5g}   [{lo:.5g}, {hi:.5g}]")
        else:
            lines.append(f"  {name:22s} {value:.5g}   (given)")
    f, a = out["friction"], out["amplifier"]
    for name, value in (("arm_coulomb", f["arm_coulomb"]), ("arm_stiction", f["arm_stiction"]),
                        ("stribeck_velocity", f["stribeck_velocity"]), ("deadband", a["deadband"]),
                        ("deadband_negative", a["deadband_negative"]), ("gain", a["gain"]), ("offset", a["offset"]),
                        ("delay_ticks", out["delay_ticks"])):
        lo, hi = out["confidence"][name]
        lines.append(f"  {name:22s} {value:.5g}   [{lo:.5g}, {hi:.5g}]")
    r = out["residual_rms"]
    held = f"{1e3 * r['held_out']:.2f} mrad held out" if r["held_out"] is not None else "nothing held out (record longer)"
    lines.append(f"residual RMS: {1e3 * r['fit']:.2f} mrad fitted, {held} "
                 f"({out['segments']['fitted']} + {out['segments']['held_out']} segments)")
    fits = out["model_fits"]
    lines.append(f"model fits: {'yes' if fits['value'] else 'NO'}: {fits['reason']}")
    c = out["compensation"]
    lines.append(f"suggested controller.compensation: deadband {c['deadband']:.3f} V, coulomb {c['coulomb']:.3f} V")
    return "\n".join(lines)
