"""`rip-daemon commission`: from an unknown rig to a checked, tuned config, each step printed.

1 signs and zeros, 2 identify, 3 design, 4 check (margins and a sweep over rigs drawn from the
identified uncertainty, retuned in stated steps), 5 write `-o` (never over a file), 6 verify on the rig.
Every experiment keeps identify's limits; Ctrl-C or SIGTERM at any step leaves the motor at 0 V
and writes no config.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
from pathlib import Path
from typing import Any, Callable

from rip_daemon.errors import EXIT_FAULT, EXIT_NOT_TUNED, UsageError
from rip_daemon.interrupts import EXIT_INTERRUPTED, closing_said, interrupts_as_ctrl_c


class NotTuned(RuntimeError):
    """Commissioning found no config it can trust (exit 5): the model does not fit, or no design passed."""


def add_parser(sub: Any, positive_float: Callable[[str], float]) -> None:
    c = sub.add_parser("commission", help="signs, identify, design, check and verify: a tuned config in one command",
                       description="From a rig's config to a tuned one: the sign check, identify, the design, the "
                                   "check over rigs drawn from the identified uncertainty, the config written, "
                                   "its verification.",
                       epilog="exit 0 tuned (and verified unless --no-verify); 1 a file could not be written "
                              "(the config or the report); 2 bad input (the command line or the config, refused "
                              "before anything moves); 3 a driver fault; 4 a step stopped on a limit, a sign or zero "
                              "to change, or a failed verification; 5 no config it can trust (no config written; "
                              "--json still prints the steps that ran and the reason, --report writes them unless "
                              "identify had no fit); 130 interrupted (the message says how the driver ended: 0 V, "
                              "or that it may still be energised; no config written unless step 5 had written it)")
    c.add_argument("--config", required=True, help="the rig's config: its driver, limits, telemetry and control are "
                   "kept; its plant: is the starting guess")
    c.add_argument("-o", "--output", required=True, metavar="tuned.yaml", help="the tuned config (never overwritten)")
    c.add_argument("--json", action="store_true", help="print the whole result as JSON")
    c.add_argument("--report", metavar="DIR", help="write DIR/commission.md and its figures (needs the `plot` extra)")
    c.add_argument("--no-verify", action="store_true", help="stop after writing the config (nothing more is driven)")
    c.add_argument("--no-swing-up", action="store_true", help="no swing-up: none designed, the check balances only, "
                   "and verification waits for a hand (the way on for a rig the voltage cannot pump to the top)")
    c.add_argument("--voltage", type=positive_float, default=3.0, help="the largest voltage the experiments may command, V (3)")
    c.add_argument("--arm-limit", type=positive_float, default=1.0,
                   help="rad either side of the start in the experiments (1.0)")
    c.add_argument("--samples", type=int, default=200, help="rigs the check draws from the identified uncertainty (200)")
    c.add_argument("--seed", type=int, default=0, help="seed of the check's draws (0)")
    c.add_argument("--workers", type=int, help="processes for the check (default: one per core)")
    c.add_argument("--dask", metavar="ADDRESS", help="run the check's samples on a Dask cluster (the `sweep` extra)")


def run(args: argparse.Namespace, load_config: Callable[[str], Any]) -> int:
    from rip_daemon.reports.plot import pyplot, require_folder

    config = load_config(args.config)
    if Path(args.output).exists():
        raise UsageError(f"-o {args.output}: the file exists (commission never overwrites a config)")
    require_folder("-o", args.output)
    if args.report:
        pyplot("--report")   # refused now, not after the motor has moved
    if args.samples < 10:
        raise UsageError(f"--samples: at least 10 (the check's verdict is a fraction), got {args.samples}")
    if config.driver.kind == "sim" and config.driver.settings.dynamics == "linear":
        raise UsageError("commission: driver.sim.dynamics is linear: the experiments swing the hanging pendulum, "
                         "which only the nonlinear plant has (nothing was driven)")
    so_far = _SoFar(result={"config": args.config, "output": args.output}, period_s=config.period_s)
    try:
        with interrupts_as_ctrl_c():
            return _commission(args, config, so_far)
    except KeyboardInterrupt as exc:
        kept = (f"the config written at step 5 stays in {args.output}; its verification did not finish"
                if so_far.written else "no config was written")
        how = str(exc) or "the motor was not being driven"   # each step that drives says how its driver closed
        print(f"commission: interrupted; {how}; {kept}", file=sys.stderr)
        return EXIT_INTERRUPTED
    except _Stopped as exc:
        print(f"commission: {exc}", file=sys.stderr)
        return EXIT_FAULT
    except NotTuned as exc:
        print(f"commission: {exc}; no config was written", file=sys.stderr)
        _refused(args, so_far, str(exc))
        return EXIT_NOT_TUNED


@dataclasses.dataclass
class _SoFar:
    """What the steps have found so far: the result printed at the end, and what a report draws."""
    result: dict[str, Any]
    period_s: float
    written: bool = False          # step 5 wrote the output
    recordings: list[Any] = dataclasses.field(default_factory=list)
    fit: Any = None
    samples: list[dict[str, Any]] = dataclasses.field(default_factory=list)


def _refused(args: argparse.Namespace, so_far: _SoFar, reason: str) -> None:
    """Exit 5 still gives what --json and --report asked for: the steps that ran, and why it stopped.
    A report needs identify's fit; without one (or if writing it fails) stderr says why there is none."""
    result = {**so_far.result, "output": None, "refused": reason}
    if args.report:
        if so_far.fit is None:
            print(f"commission: no report in {args.report}: it stopped before identify had a fit to show",
                  file=sys.stderr)
        else:
            from rip_daemon.commission.report import write_report

            try:
                result["report"] = write_report(args.report, result, so_far.recordings, so_far.fit,
                                                so_far.period_s, so_far.samples, None)
            except Exception as exc:  # noqa: BLE001 - said; the refusal and its --json still go out
                print(f"commission: no report in {args.report}: {type(exc).__name__}: {exc}", file=sys.stderr)
    if args.json:
        from rip_daemon.jsonable import plain

        print(json.dumps(plain(result), indent=2))


def require_model_fits(identified: dict[str, Any]) -> None:
    """Stop (NotTuned, exit 5) when identify judged that its model does not describe the rig."""
    fits = identified.get("model_fits") or {}
    if fits.get("value") is False:   # identify's judgement of its own model: {value, reason}
        raise NotTuned(f"the model does not fit this rig ({fits.get('reason', 'no reason given')})")


def say(step: int, text: str) -> None:
    print(f"commission {step}/6: {text}", file=sys.stderr, flush=True)


def _commission(args: argparse.Namespace, config: Any, so_far: _SoFar) -> int:
    from rip_daemon.commission.signs import SignsWrong

    say(1, "signs and zeros (pendulum hanging; a small arm pulse)")
    try:
        signs = _check_signs(config, args.voltage)
    except SignsWrong as exc:
        print(f"commission: signs and zeros: {exc}", file=sys.stderr)
        return EXIT_FAULT
    say(1, f"ok: arm correlation {signs.arm_correlation:+.2f}, pendulum {signs.pendulum_correlation:+.2f}")
    result = so_far.result
    result["signs"] = signs.as_dict()
    say(2, "identify (experiments with the pendulum hanging, then the fit)")
    recordings, fit, identified = _identify(config, args)
    so_far.recordings, so_far.fit = recordings, fit
    result["identified"] = identified
    rig_s = (len(signs.rows) + sum(len(r) for r in recordings)) * config.period_s   # the rig's time, not the host's
    require_model_fits(identified)
    say(3, "design from the identified model")
    tuned, data, stated = _design(config, identified, swing_up=not args.no_swing_up)
    result["stated_defaults"] = stated
    for line in stated:  # what it chose that the input did not say (also in the file's header)
        say(3, f"default: {line}")
    say(4, f"check: margins and {args.samples} rigs drawn from the identified uncertainty")
    tuned, data, check, samples = _check(tuned, data, identified, args, so_far)
    result["check"] = check
    say(5, f"write {args.output}")
    from rip_daemon.commission.output import config_text, header, write_new

    write_new(args.output, config_text(header(identified, check, stated, args.config), data))
    so_far.written = True
    result["verify"] = None
    verify_rows = None
    if not args.no_verify:
        say(6, "verify on the rig: " + ("swing up" if not args.no_swing_up else "hold the pendulum up by hand")
            + ", hold 10 s, a shaped 0.5 rad move and back")
        result["verify"] = _verify(tuned, swing_up=not args.no_swing_up)
        verify_rows = result["verify"].pop("rows", None)
        rig_s += result["verify"]["ticks"] * config.period_s
    else:
        say(6, "verification not run (--no-verify): nothing more is driven")
    result["rig_time_s"] = rig_s
    if args.report:
        from rip_daemon.commission.report import write_report

        result["report"] = write_report(args.report, result, recordings, fit, config.period_s, samples, verify_rows)
    from rip_daemon.jsonable import plain

    print(json.dumps(plain(result), indent=2) if args.json else text(result))
    verified = result["verify"] is None or result["verify"]["passed"]
    return 0 if verified else EXIT_FAULT


def _sim_hanging(config: Any) -> Any:
    """The driver's settings for an experiment; the sim starts hanging at rest, without faults."""
    if config.driver.kind != "sim":
        return config.driver.settings
    from rip_daemon.run.session import with_sim_driver

    return dataclasses.replace(with_sim_driver(config, initial_state=(0.0, math.pi, 0.0, 0.0)).driver.settings,
                               faults=(), pushes=())


def _check_signs(config: Any, voltage: float) -> Any:
    from hal import DriverContext, create_driver
    from rip_daemon.commission.signs import check_signs, nominal_response, sign_keys
    from rip_daemon.run.clock import MonotonicClock, VirtualClock

    settings = _sim_hanging(config)
    realtime = config.driver.kind != "sim" or settings.realtime
    clock = MonotonicClock() if realtime else VirtualClock()
    limit = min(voltage, config.limits.voltage)
    driver = create_driver(config.driver.kind, settings,
                           DriverContext(clock=clock.now, voltage_limit=limit, period_s=config.period_s))
    with closing_said(driver):   # an interrupt: check_signs's `with driver` has closed it; say how
        return check_signs(driver, clock.sleep_until, clock.now, config.period_s, limit,
                           nominal_response(config.plant, config.period_s), sign_keys(config.driver.kind),
                           max_jump=config.limits.max_jump)


def _identify(config: Any, args: argparse.Namespace) -> tuple[list[Any], Any, dict[str, Any]]:
    from rip_daemon.identify.command import FITTING, IdentifyStopped, record
    from rip_daemon.identify.fit import describe, fit

    options = argparse.Namespace(voltage=args.voltage, arm_limit=args.arm_limit, record=None)
    try:
        recordings = [record(config, options)]
    except IdentifyStopped as exc:
        raise _Stopped(str(exc)) from None
    print(FITTING, file=sys.stderr)
    try:
        result = fit(recordings, config.plant, config.period_s)
    except ValueError as exc:
        raise NotTuned(f"identify: {exc}") from None
    return recordings, result, describe(result)


class _Stopped(RuntimeError):
    """An experiment stopped on a safety limit (exit 4, as identify's)."""


def _design(config: Any, identified: dict[str, Any], swing_up: bool) -> tuple[Any, dict[str, Any], list[str]]:
    from rip_daemon.commission.tuning import tuned_data
    from rip_daemon.config import config_from_data
    from rip_daemon.config_yaml import parse_yaml
    from rip_daemon.errors import SettingError

    if swing_up:   # a rig the voltage limit cannot pump to the top fails every swing-up sample: say why now
        from furuta import FurutaParameters
        from rip_daemon.control.swing_up_reach import bang_bang_reach

        reach = bang_bang_reach(FurutaParameters(**identified["plant"]), config.limits.voltage, config.period_s)
        if not reach.reachable:
            raise NotTuned(f"no swing-up can reach the upright on the identified rig: even bang-bang pumping at "
                           f"+/-{config.limits.voltage:g} V gets {100 * reach.fraction:.0f} % of the upright energy "
                           f"(pendulum damping {identified['plant']['pendulum_damping']:.2g} N m s/rad); "
                           f"commission with --no-swing-up, and start with the hand holding it up")
    base = parse_yaml(Path(config.source).read_text()) if getattr(config, "source", None) else {}
    data, stated = tuned_data(base, identified, config.limits.voltage, config.period_s, swing_up,
                              steps=list((base.get("reference") or {}).get("steps") or []) or None)
    try:
        tuned = config_from_data(data, "the tuned config")
        from rip_daemon.run.session import design_from_config

        design_from_config(tuned)
    except SettingError as exc:
        raise NotTuned(f"the identified model gives no usable design ({exc})") from None
    return tuned, data, stated


def _check(tuned: Any, data: dict[str, Any], identified: dict[str, Any], args: argparse.Namespace,
           so_far: _SoFar) -> tuple[Any, dict[str, Any], dict[str, Any], list[dict[str, Any]]]:
    from rip_daemon.commission.check import PASS_FRACTION, CheckSpec, passed_fraction, run_check_sample
    from rip_daemon.commission.tuning import retune_steps
    from rip_daemon.config import config_from_data
    from rip_daemon.errors import SettingError
    from rip_daemon.robustness.margins import margins
    from rip_daemon.robustness.sweep import run_samples, stderr_progress
    from rip_daemon.run.session import design_from_config

    conf = identified["confidence"]
    intervals = {k: tuple(v) for k, v in conf.items() if k in identified["plant"]}
    if identified.get("covariance") is None:   # its intervals are not finite either: nothing to draw from
        raise NotTuned("identify could not compute its joint uncertainty (an entry of its covariance is not "
                       "finite), so the check has no rigs to draw; a longer excitation or a larger --voltage "
                       "gives the fit more to go on")
    attempts, retuned = [], []
    steps = [None, *retune_steps()]
    import copy

    for step in steps:
        try:
            if step is not None:
                data = copy.deepcopy(data)
                step.apply(data)
                retuned.append(step.what)
                tuned = config_from_data(data, "the tuned config")
            design = design_from_config(tuned)
        except SettingError as exc:   # a retuned design the loader or the design refuses: not bad input
            raise NotTuned(f"the retuned design ({', '.join(retuned)}) is not usable ({exc})") from None
        spec = CheckSpec(config=tuned, intervals=intervals, coulomb=tuple(conf["arm_coulomb"]),
                         deadband=tuple(conf["deadband"]), seed=args.seed,
                         swing_up=tuned.controller.swing_up is not None,
                         delay_ticks=tuple(conf.get("delay_ticks", (0.0, 0.0))),
                         covariance=identified.get("covariance"))
        samples = run_samples(spec, args.samples, workers=args.workers or os.cpu_count() or 1,
                              dask_address=args.dask, progress=stderr_progress("commission 4/6"),
                              task=run_check_sample)
        fraction = passed_fraction(samples)
        label = "as designed" if step is None else "retuned: " + ", ".join(retuned)
        attempts.append({"design": label, "fraction": fraction})
        so_far.samples = samples
        so_far.result["check"] = {"samples": len(samples), "passed": sum(s["passed"] for s in samples),
                                  "fraction": fraction, "swing_up": spec.swing_up, "margins": margins(design),
                                  "seed": args.seed, "attempts": attempts, "retuned": retuned,
                                  "drawn_from": "covariance"}
        say(4, f"{label}: {100 * fraction:.1f} % of {len(samples)} rigs passed")
        if fraction >= PASS_FRACTION:
            return tuned, data, so_far.result["check"], samples
    raise NotTuned("no design passed the check ("
                   + "; ".join(f"{a['design']}: {100 * a['fraction']:.1f} %" for a in attempts)
                   + f"; at least {100 * PASS_FRACTION:.0f} % needed)")


def _verify(tuned: Any, swing_up: bool) -> dict[str, Any]:
    from rip_daemon.commission.verify import verify

    if tuned.driver.kind == "sim" and swing_up:
        from rip_daemon.run.session import with_sim_driver

        tuned = with_sim_driver(tuned, initial_state=(0.0, math.pi, 0.0, 0.0))
    return verify(tuned, swing_up)


def text(result: dict[str, Any]) -> str:
    check, v = result["check"], result["verify"]
    lines = [f"commissioned: {result['output']}",
             f"  check: {check['passed']}/{check['samples']} rigs drawn from the identified uncertainty passed "
             f"({100 * check['fraction']:.1f} %)" + (f"; retuned: {', '.join(check['retuned'])}" if check["retuned"] else ""),
             f"  margins: phase {check['margins']['phase_margin_deg']:.1f} deg, delay "
             f"{1e3 * (check['margins']['delay_margin_s'] or 0):.1f} ms"]
    if v is None:
        lines.append("  verify: not run (--no-verify)")
    else:
        def f(key: str) -> str:
            return f"{v[key]:.4f}" if isinstance(v.get(key), float) else str(v.get(key))
        lines.append(f"  verify: {'passed' if v['passed'] else 'FAILED: ' + str(v['why'])}; swing-up {f('swing_up_s')} s, "
                     f"hold error {f('hold_error_rad')} rad, after the move {f('move_error_rad')} rad, "
                     f"max |beta| {f('max_abs_beta_rad')} rad")
    lines.append(f"  rig time: {result['rig_time_s']:.1f} s")
    if result.get("report"):
        lines.append(f"  report: {', '.join(result['report'])}")
    return "\n".join(lines)

