"""Run the benchmarks, keep their JSON in docs/benchmarks/, and write docs/benchmarks.md from it.

    python benchmarks/run_all.py                  # the short ones (about 8 minutes)
    python benchmarks/run_all.py --long           # also the 10-minute run and the 1-hour soak
    python benchmarks/run_all.py --render-only    # rewrite docs/benchmarks.md from the saved JSON

Every figure in docs/benchmarks.md is read from those JSON files; none is typed by hand.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
OUT = REPO / "docs" / "benchmarks"

SHORT = {
    "controller_step": ["benchmarks/controller_step.py"],
    "simulate_rtf": ["benchmarks/simulate_rtf.py"],
    "loop_latency": ["benchmarks/loop_latency.py", "--rounds", "3", "--seconds", "20"],
    "stop_latency": ["benchmarks/stop_latency.py", "--trials", "3"],
    "socket_flood": ["benchmarks/socket_flood.py", "--rounds", "2", "--seconds", "15"],
    "driver_io": ["benchmarks/driver_io.py"],
    "frozen_encoder": ["benchmarks/frozen_encoder.py", "--hours", "1"],
    "frozen_encoder_bound": ["benchmarks/frozen_encoder_bound.py"],
    # the family of rigs, frictional and ideal: two seeds' sets, reported apart (issue 20, 5)
    "frozen_encoder_rigs": ["benchmarks/frozen_encoder_rigs.py", "--seed", "1", "--seed", "2"],
    "frozen_encoder_rigs_old_rule": ["benchmarks/frozen_encoder_rigs.py", "--seed", "1", "--seed", "2",
                                     "--margin-minutes", "0", "--old-rule"],
    # the breakaway probe's wait: off (the rules as before it), and longer than the shipped 0.2 s;
    # and the shipped wait on a third seed's set, drawn after the wait was chosen on the first two
    "frozen_encoder_rigs_no_probe": ["benchmarks/frozen_encoder_rigs.py", "--seed", "1", "--seed", "2",
                                     "--stuck-arm-probe", "0"],
    "frozen_encoder_rigs_probe_0.3": ["benchmarks/frozen_encoder_rigs.py", "--seed", "1", "--seed", "2",
                                      "--stuck-arm-probe", "0.3"],
    "frozen_encoder_rigs_probe_0.4": ["benchmarks/frozen_encoder_rigs.py", "--seed", "1", "--seed", "2",
                                      "--stuck-arm-probe", "0.4"],
    "frozen_encoder_rigs_seed3": ["benchmarks/frozen_encoder_rigs.py", "--seed", "3"],
    # and its false trips over the margin runs too (no freezes)
    "frozen_encoder_rigs_old_rule_margin": ["benchmarks/frozen_encoder_rigs.py", "--seed", "1", "--seed", "2",
                                            "--moments", "0", "--old-rule"],
    # the same with the voltage disturbance held 4 periods (50 Hz) and 20 (0.1 s, the soak's shape)
    "frozen_encoder_bound_hold4": ["benchmarks/frozen_encoder_bound.py", "--hold", "4"],
    "frozen_encoder_bound_hold20": ["benchmarks/frozen_encoder_bound.py", "--hold", "20"],
    "friction_compensation": ["benchmarks/friction_compensation.py"],
    # other rigs of the same family and other starts, for the laws that matter (not tuned on)
    "friction_compensation_check": ["benchmarks/friction_compensation.py", "--rigs", "check", "--laws",
                                    "feedforward + disturbance observer (the issue-10 law);"
                                    "feedforward 75 % + disturbance observer;learnt, rate 3;rest threshold 0.4 V;"
                                    "the shipped config's law (learnt, rate 3, rest threshold 0.4 V);"
                                    "the shipped law started from 75 % of the config's friction and deadband"],
    "robustness_speed": ["benchmarks/robustness_speed.py"],
    "identify_sim": ["benchmarks/identify_sim.py"],   # 10 seeds of the goal rig, 20 rigs of the family
    "swing_up": ["benchmarks/swing_up.py"],
    "shaping": ["benchmarks/shaping.py"],
    # the issue-20 side-by-side: the shipped show config against its fixed-compensation baseline,
    # on the benchmarks' own seeds and on held-out ones
    "swing_up_before": ["benchmarks/swing_up.py", "--config", "benchmarks/configs/show-sim-fixed-compensation.yaml"],
    "swing_up_seed4242": ["benchmarks/swing_up.py", "--seed", "4242"],
    "swing_up_before_seed4242": ["benchmarks/swing_up.py", "--seed", "4242", "--config",
                                 "benchmarks/configs/show-sim-fixed-compensation.yaml"],
    "shaping_before": ["benchmarks/shaping.py", "--config", "benchmarks/configs/show-sim-fixed-compensation.yaml"],
    "shaping_seed23": ["benchmarks/shaping.py", "--seed", "23", "--rigs", "20"],
    "shaping_before_seed23": ["benchmarks/shaping.py", "--seed", "23", "--rigs", "20", "--config",
                              "benchmarks/configs/show-sim-fixed-compensation.yaml"],
    "live_latency": ["benchmarks/live_latency.py", "--rounds", "5", "--seconds", "15"],
    "input_delay": ["benchmarks/input_delay.py"],
    "host_stall": ["benchmarks/host_stall.py", "--repeats", "10", "--seeds", "12"],
    "plan_ticks": ["benchmarks/plan_ticks.py", "--seeds", "10"],
    "process_memory": ["benchmarks/process_memory.py", "--rounds", "3", "--baseline-commit", "0b06446"],
    "driver_latency": ["benchmarks/driver_latency.py", "--rounds", "5", "--duration", "15"],
    "commission": ["benchmarks/commission.py", "--rigs", "10"],
}
LONG = {
    "run_10min": ["benchmarks/soak.py", "--seconds", "600"],
    "soak_1h": ["benchmarks/soak.py", "--seconds", "3600", "--disturbance", "random,0.5,10", "--noise", "0.0005"],
    # the same with the overrun fault made tolerant of this VM's stalls, so the frozen-encoder rules
    # are watched for the whole time (the overruns are still counted and reported)
    "run_10min_tolerant": ["benchmarks/soak.py", "--seconds", "600", "--max-consecutive-overruns", "50"],
    "soak_1h_tolerant": ["benchmarks/soak.py", "--seconds", "3600", "--disturbance", "random,0.5,10",
                         "--noise", "0.0005", "--max-consecutive-overruns", "50"],
    # the delay benchmark on seeds it was not written on, and with the frozen-encoder rule as shipped
    "input_delay_other_seeds": ["benchmarks/input_delay.py", "--first-seed", "100"],
    "input_delay_default_limits": ["benchmarks/input_delay.py", "--default-limits"],
}


def heading(title: str, rec: dict) -> list[str]:
    """A section's first lines: its title, then the command and when and where it ran."""
    return [title, "", f"`{rec['command']}` ({rec['finished']}, {rec['git']})", ""]


def goal_cell(met: object) -> str:
    return "n/a" if met is None else "yes" if met else "no"


def run(name: str, args: list[str]) -> None:
    started = time.time()
    git = _git()  # the tree the run starts from (docs may be edited while a long one runs)
    proc = subprocess.run([sys.executable, *args], capture_output=True, text=True, cwd=REPO)
    if proc.returncode != 0:
        raise SystemExit(f"{name} failed (exit {proc.returncode}):\n{proc.stderr[-3000:]}")
    data = json.loads(proc.stdout)
    record = {"command": "python " + " ".join(args), "finished": time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime()),
              "wall_s": round(time.time() - started, 1), "git": git, "result": data}
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / f"{name}.json").write_text(json.dumps(record, indent=2) + "\n")
    print(f"{name}: done in {record['wall_s']} s", file=sys.stderr)


def _git() -> str:
    """The commit, with "-dirty" when anything but the benchmark records themselves is changed
    (a run of several benchmarks writes the earlier ones' JSON before the later ones start)."""
    try:
        head = subprocess.run(["git", "describe", "--always"], capture_output=True, text=True, cwd=REPO).stdout.strip()
        changed = subprocess.run(["git", "status", "--porcelain", "--", ".", ":!docs/benchmarks", ":!docs/benchmarks.md"],
                                 capture_output=True, text=True, cwd=REPO).stdout.strip()
    except OSError:
        return "unknown"
    return head + ("-dirty" if changed else "")


def load(name: str):
    path = OUT / f"{name}.json"
    return json.loads(path.read_text()) if path.exists() else None


def f(v, digits=1):
    return "-" if v is None else (f"{v:.{digits}f}" if isinstance(v, float) else str(v))


def cell(text: str) -> str:
    """Text for a Markdown table cell (a fault reason may hold |beta|)."""
    return text.replace("|", "\\|")


def render() -> str:
    lines = ["# Benchmarks: measured figures", "",
             "Generated by `python benchmarks/run_all.py` from the JSON it keeps in `docs/benchmarks/`",
             "(each file also records its command, time and git commit). Measured on this project's",
             "machines: small shared 2-core VMs, so absolute times move from run to run; the ratios",
             "against a baseline measured in the same run are the figures to compare.", ""]
    rec = load("controller_step")
    if rec:
        r = rec["result"]
        lines += [*heading("## Controller step (issue 2)", rec),
                  "| implementation | p50 (us) | p99 (us) |", "|---|---|---|",
                  f"| rip-daemon controller (plain floats) | {f(r['plain']['p50_us'], 2)} | {f(r['plain']['p99_us'], 2)} |",
                  f"| numpy matrices, same law | {f(r['numpy']['p50_us'], 2)} | {f(r['numpy']['p99_us'], 2)} |", "",
                  f"Ratio numpy / plain: p50 {f(r['ratio_numpy_over_plain']['p50'])}x, p99 "
                  f"{f(r['ratio_numpy_over_plain']['p99'])}x. Target p99 <= 30 us: "
                  f"{'met' if r['target']['met'] else 'NOT met'} ({r['ticks']} ticks).", ""]
    rec = load("simulate_rtf")
    if rec:
        r = rec["result"]
        lines += [*heading("## The 40-s paper scenario through `simulate` (issue 2)", rec),
                  "| simulator | wall (s, median) | real-time factor |", "|---|---|---|",
                  f"| rip-daemon simulate (the daemon's loop, lockstep) | {f(r['rip_daemon']['wall_s_median'], 3)} | {f(r['rip_daemon']['realtime_factor_median'])}x |",
                  f"| python-control input_output_response, same closed loop | {f(r['python_control']['wall_s_median'], 3)} | {f(r['python_control']['realtime_factor_median'])}x |", "",
                  f"Ratio: {f(r['ratio_rtf_rip_daemon_over_python_control'])}x. Target >= 100x: "
                  f"{'met' if r['target']['met'] else 'NOT met'}.", ""]
    rec = load("loop_latency")
    if rec:
        r = rec["result"]
        lines += [*heading("## Loop latency against cyclictest (issue 3)", rec),
                  "All at SCHED_FIFO 80, 5 ms period, absolute deadlines; runs alternated. The daemon as shipped "
                  "(loop.realtime.spin_us 100: the sleep ends 100 us early and the loop reads the clock to the "
                  "deadline) and with spin_us 0 (the sleep alone); its latency is the tick's start after the "
                  "deadline. CPU: the daemon's and its children's over the run, start-up included.", "",
                  "| round | daemon p50 / p99 / max (us) | daemon late ticks | no spin p50 / p99 / max (us) | "
                  "compute p99, shipped / no spin (us) | CPU, shipped / no spin (share of a core) | "
                  "cyclictest p50 / p99 / max (us) | cyclictest late | p99 ratio, shipped / no spin (judged) |",
                  "|---|---|---|---|---|---|---|---|---|"]
        for i, rd in enumerate(r["rounds"], 1):
            d, n, c = rd["daemon"], rd["daemon_no_spin"], rd["cyclictest"]
            lines.append(f"| {i} | {f(d['p50_us'])} / {f(d['p99_us'])} / {f(d['max_us'])} | {d['late_ticks']} | "
                         f"{f(n['p50_us'])} / {f(n['p99_us'])} / {f(n['max_us'])} | "
                         f"{f(d.get('compute_p99_us'))} / {f(n.get('compute_p99_us'))} | "
                         f"{f(d['cpu_share_of_a_core'], 4)} / {f(n['cpu_share_of_a_core'], 4)} | "
                         f"{f(c['p50_us'])} / {f(c['p99_us'])} / {f(c['max_us'])} | {c['late_ticks']} | "
                         f"{f(rd['p99_ratio'], 2)} / {f(rd['p99_ratio_no_spin'], 2)} |")
        lines += ["", f"The wake-up (the daemon without the spin): median p99 ratio "
                  f"{f(r['p99_ratio_no_spin_median'], 2)}; target <= {r['target']['p99_ratio_at_most']:g}: "
                  f"{'met' if r['target']['met'] else 'NOT met'}. The tick's start as shipped (the spin): median "
                  f"p99 ratio {f(r['p99_ratio_median'], 2)} (the wake-up is spent before the deadline, so this is "
                  "when ticks start, not how fast the loop wakes). CPU difference, shipped minus no spin, median "
                  f"over the rounds: {f(100 * r['spin_cpu_share_median'], 2)} % of a core, run-to-run variation "
                  "included (the spin itself is at most 2 %).", ""]
    rec = load("stop_latency")
    if rec:
        s = rec["result"]["summary"]
        lines += [*heading("## Stop to exit (issue 3)", rec),
                  "| how | median (s) | max (s) | every run ended with a 0 V `stopped` row, exit 0 |", "|---|---|---|---|"]
        for how in ("socket", "sigterm", "cli"):
            lines.append(f"| {how} | {f(s[how]['median_s'], 3)} | {f(s[how]['max_s'], 3)} | {s[how]['all_ended_at_0V_stopped']} |")
        lines += ["", "`cli` includes starting the `rip-daemon stop` Python process. Target under 1 s: "
                  f"{'met' if rec['result']['target']['met'] else 'NOT met'}.", ""]
    rec = load("socket_flood")
    if rec:
        r = rec["result"]
        lines += [*heading("## Control socket flooded with bad requests (issue 5)", rec),
                  "| round | quiet p99 (us) | flooded p99 (us) | requests / error replies | ratio |", "|---|---|---|---|---|"]
        for i, rd in enumerate(r["rounds"], 1):
            q, fl = rd["quiet"], rd["flooded"]
            lines.append(f"| {i} | {f(q['p99_us'])} | {f(fl['p99_us'])} | {fl['requests_sent']} / {fl['error_replies']} | {f(rd['p99_ratio'], 2)} |")
        lines += ["", f"Median p99 ratio {f(r['p99_ratio_median'], 2)}.", ""]
    rec = load("driver_io")
    if rec:
        lines += [*heading("## Driver I/O (issue 4)", rec),
                  "The full JSON is in `docs/benchmarks/driver_io.json`.", "", "```json",
                  json.dumps(_driver_summary(rec["result"]), indent=2), "```", ""]
    rec = load("frozen_encoder")
    if rec:
        r = rec["result"]
        lines += [*heading("## Frozen encoders: detection against false trips (issue 9)", rec),
                  f"`limits.frozen_residual` {r['limits.frozen_residual_rad']} rad, `limits.frozen_time` "
                  f"{r['limits.frozen_time_s']} s. Faults injected at {len(r['detections']['frozen_encoder'])} "
                  "moments of the paper's schedule (lockstep sim); `frozen_pendulum_encoder` freezes the pendulum "
                  "count only, `frozen_encoder` both counts. *model*: caught by the arm's motion; *count*: by "
                  "the count standing still for `frozen_time`.", "",
                  "| frozen at (s) | pendulum only: detected after (s) | by | true \\|beta\\| then (rad) | past the fall limit after (s) "
                  "| both: detected after (s) | by | true \\|beta\\| then (rad) | past the fall limit after (s) |",
                  "|---|---|---|---|---|---|---|---|---|"]
        for p, b in zip(r["detections"]["frozen_pendulum_encoder"], r["detections"]["frozen_encoder"]):
            cells = [str(p["at"])]
            for d in (p, b):
                cells += [f(d["detected_after_s"], 3), "model" if d["by_model"] else "count",
                          f(d["true_abs_beta_at_detection"], 3), f(d["true_beta_past_fall_limit_after_s"], 3)]
            lines.append("| " + " | ".join(cells) + " |")
        for kind, sm in r["summary"].items():
            got = sorted(d["detected_after_s"] for d in r["detections"][kind] if d["detected_after_s"] is not None)
            spread = (f" (median {f(got[len(got) // 2], 3)} s, range {f(got[0], 3)}-{f(got[-1], 3)} s, over "
                      "moments of one trajectory; the rig families below give the distribution over rigs)") if got else ""
            lines.append(f"\n`{kind}`{spread}: within 0.3 s in {sm['detected_within_0.3_s']} of {sm['cases']}, at most "
                         f"{f(sm['detected_after_s_max'], 3)} s, true \\|beta\\| at detection at most "
                         f"{f(sm['true_abs_beta_at_detection_max'], 3)} rad, all before the fall limit: "
                         f"{sm['all_detected_before_the_fall_limit']}.")
        lines += ["", f"Normal balancing, {r['simulated_hours_per_case']} simulated hours per case, no sensor noise, "
                  "every rule armed:", "",
                  "| case | balanced (s) | pendulum count held (s) | both counts held (s) | largest residual (rad) "
                  "| false trip | fault |", "|---|---|---|---|---|---|---|"]
        for name, m in r["margins"].items():
            lines.append(f"| {name} | {m['balanced_s']} | {f(m['longest_hold_s'], 3)} | {f(m['longest_both_held_s'], 3)} | "
                         f"{f(m['largest_residual_rad'], 4)} | {'yes' if m['false_trip'] else 'no'} | "
                         f"{cell(m['fault'] or 'none')} |")
        lines += ["", f"False trips: {r['false_trips']} in {r['balanced_hours']} h of balancing. Margins: frozen_time / longest hold "
                  f"{f(r['margin_ratio_frozen_time_over_longest_hold'], 2)}x, frozen_residual / largest residual "
                  f"{f(r['margin_ratio_frozen_residual_over_largest'], 2)}x.", ""]
    rec = load("frozen_encoder_bound")
    if rec:
        r, sm = rec["result"], rec["result"]["summary"]
        g, window = r["one_count_of_gravity_Nm"], r["window_s"]
        torque_cases = sm["indistinguishable_through_window_with_a_pendulum_torque"]
        hidden = sm["indistinguishable_through_window_voltage_only"]
        shape = ("of any shape the loop can see (a new value each period)" if r["voltage_held_periods"] == 1
                 else f"held for {r['voltage_held_periods']} periods at a time")
        lines += [*heading("## Frozen pendulum encoder: how soon any rule could know (issue 9)", rec),
                  f"Issue 9 asks for a frozen pendulum encoder to be caught within {window} s. A rule sees only the "
                  "readings and the voltages it wrote, so it can fault a freeze only once no working encoder could "
                  f"have given the same readings. For each of {sm['cases']} freeze moments (the 15 above and more at "
                  "random) the benchmark searches for such a *legitimate run*: the frozen run's own true motion until "
                  f"{r['branch_s']} s before the freeze, from there the same rig with a voltage disturbance at the motor "
                  f"{shape}, at most {r['voltage_disturbance_max_V']} V, and, in the last column, a torque on the "
                  f"pendulum too, every reading the same as the frozen run's until {window} s after the freeze. What "
                  "it finds is replayed through the daemon's loop on the sim with a working encoder.", "",
                  "- *indistinguishable until*: a time after the freeze through which a voltage-only legitimate "
                  "run was found that replays with every reading and every voltage the same, so no rule that "
                  "tolerates such a disturbance can fault the freeze by then (a lower bound: the search does "
                  "not try every tick).",
                  "- *differing*: readings and voltages of the replay that differ from the frozen run's. 0: "
                  "indistinguishable. More: the linear programme's candidate does not survive the nonlinear "
                  "plant, so it proves nothing.",
                  f"- Torques in N m and as a multiple of gravity's torque on the pendulum one count from upright "
                  f"({g:.3g} N m). *none*: no run within the voltage bound, whatever the torque.", "",
                  "| frozen at (s) | daemon detected after (s) | indistinguishable until (s) | voltage only: "
                  "\\|voltage\\| max (V), differing | with a pendulum torque: \\|torque\\| max (N m, x one count "
                  "of gravity), \\|voltage\\| max (V), differing |",
                  "|---|---|---|---|---|"]

        def differing(run: dict) -> str:
            return f"{run['replayed']['readings_that_differ']}/{run['replayed']['voltages_that_differ']}"

        for c in rec["result"]["cases"]:
            v, w = c["voltage_only"], c["voltage_and_pendulum_torque"]
            lines.append(f"| {c['at']} | {f(c['detected_after_s'], 3)} | {f(c['indistinguishable_until_s'], 3)} | "
                         + (f"{v['voltage_max_abs_V']:.3f}, {differing(v)}" if v else "none") + " | "
                         + (f"{w['pendulum_torque_max_abs_Nm']:.2e} ({w['torque_over_one_count_of_gravity']:.2f}x), "
                            f"{w['voltage_max_abs_V']:.2f}, {differing(w)}" if w else "none") + " |")
        lines += ["", f"Caught by the daemon within {window} s: {sm['detected_within_window']} of {sm['cases']} (at most "
                  f"{f(sm['detected_after_s_max'], 3)} s). Indistinguishable through {window} s from a working encoder "
                  f"with the voltage disturbance alone: {len(hidden)} ({', '.join(str(a) for a in hidden) or 'none'}); "
                  f"no rule that tolerates that disturbance can catch those within {window} s. With a small torque on "
                  f"the pendulum as well: {len(torque_cases)} more ("
                  + (", ".join(f"{c['at']} with {c['torque_Nm']:.2e} N m" for c in torque_cases) or "none")
                  + "). The daemon faults a freeze a median "
                  f"{f(sm['detection_after_indistinguishable_s_median'], 3)} s (at most "
                  f"{f(sm['detection_after_indistinguishable_s_max'], 3)} s) after *indistinguishable until*: at each "
                  "moment it is at most that far behind an ideal rule that tolerates these disturbances. The "
                  "daemon's own rules, run on those working rigs, fault (a false trip there): "
                  + (", ".join(f"{x['at']} ({x['search']}): {x['fault']}" for x in sm["daemon_faults_on_the_working_rigs"])
                     or "no fault") + ".", ""]
        slower = [x for x in (load("frozen_encoder_bound_hold4"), load("frozen_encoder_bound_hold20")) if x]
        if slower:
            lines += ["The same search with a slower disturbance (a rule that may assume it changes no faster):", "",
                      "| disturbances held (periods) | command | indistinguishable through the window, voltage only | "
                      "with a pendulum torque too | programmes the solver could not settle (counted as no run) |",
                      "|---|---|---|---|---|"]
            for x in [rec, *slower]:
                xs = x["result"]["summary"]
                lines.append(f"| {x['result']['voltage_held_periods']} | `{x['command']}` ({x['git']}) | "
                             f"{len(xs['indistinguishable_through_window_voltage_only'])} | "
                             f"{len(xs['indistinguishable_through_window_with_a_pendulum_torque'])} | "
                             f"{x['result'].get('programmes_unsettled', '-')} |")
            lines.append("")
    lines += _identify_lines(load("identify_sim"))
    rec = load("robustness_speed")
    if rec:
        r = rec["result"]
        lines += [*heading("## Robustness sweep speed (issue 10)", rec),
                  f"{r['samples']} samples of {r['duration_s']:g} s on {r['cores']} cores: {r['wall_s_1_worker']} s with 1 "
                  f"worker, {r['wall_s_2_workers']} s with 2, {r['speedup_2_over_1']}x; identical results: "
                  f"{r['identical_results']}; balanced {100 * r['balanced_fraction']:.1f} %. Goal (<= 60 s, >= 1.7x): "
                  f"{'met' if r['meets_goal'] else 'not met'}.", ""]
    lines += _frozen_rigs_section(load("frozen_encoder_rigs"))
    lines += _probe_wait_lines({name: load(name) for name in PROBE_WAITS}, load("friction_compensation"))
    lines += _frozen_rigs_section(load("frozen_encoder_rigs_old_rule"), old=True)
    lines += _frozen_rigs_section(load("frozen_encoder_rigs_old_rule_margin"), old=True)
    rec = load("friction_compensation")
    if rec:
        lines += [*heading("## Holding a setpoint on frictional arms the config does not describe (issues 10, 20)", rec),
                  *friction_lines(rec["result"], full=True)]
    rec = load("friction_compensation_check")
    if rec:
        lines += [*heading("### The same on rigs and starts it was not tuned on", rec),
                  *friction_lines(rec["result"], full=True)]
    rec = load("swing_up")
    if rec:
        r = rec["result"]
        if "rigs" in r:  # issue 20's family
            lines += [*heading("## Swing-up, catch and recovery on rigs nobody tuned for (issues 11, 20)", rec),
                      f"{r['rigs']} rigs drawn from issue 20's family around `{r['config']}` ({r['rig_seeds']}: plant "
                      f"{r['family']['plant']}, pendulum damping {r['family']['pendulum_damping'][0]:g}-"
                      f"{r['family']['pendulum_damping'][1]:g}, Coulomb friction and deadband "
                      f"{r['family']['arm_coulomb_and_deadband']}), hanging at rest: caught within "
                      f"{r['criteria']['caught_within_s']:g} s and kept in {r['caught_and_kept']}, balanced by "
                      f"{r['criteria']['balanced_by_s']:g} s in {r['balanced_by_12s']}; swing-up time (the kept catch) "
                      f"median {r['swing_up_s']['p50'] if r['swing_up_s'] else '-'} s. Goal (at least "
                      f"{r['goal']['caught_and_kept_at_least']} caught and kept, all balanced by 12 s, median at most "
                      f"{r['goal']['median_swing_up_s_at_most']} s): {'met' if r['meets_goal'] else 'not met'}. "
                      f"Outcomes: " + ", ".join(f"{k} {v}" for k, v in r["outcomes"].items()) + ".", "",
                      "| | n | min | p5 | median | p95 | max |", "|---|---|---|---|---|---|---|"]
            for label, key in (("swing-up: the kept catch (s)", "swing_up_s"), ("first catch (s)", "first_catch_s"),
                               ("balanced from (s, |beta| < 0.05 held 2 s)", "balanced_from_s"),
                               ("largest arm angle (rad)", "max_abs_arm_rad"),
                               ("back up after the push (s)", "recovery_s"),
                               ("back up after the hard push (s)", "hard_push_recovery_s")):
                d = r.get(key)
                if d:
                    lines.append(f"| {label} | {d['n']} | {d['min']} | {d['p5']} | {d['p50']} | {d['p95']} | {d['max']} |")
            if r.get("push_rigs"):
                lines += ["", f"Pushed (the first {r['push_rigs']} rigs): balanced again within 8 s of the push in "
                          f"{r['recovered_after_push']}, of the hard push in {r['recovered_after_hard_push']}."]
            lines.append("")
    rec = load("shaping")
    if rec:
        r = rec["result"]
        lines += [*heading("## A full-turn move, shaped (issues 11, 20)", rec)]
        if "limits_from_the_model" in r:
            m = r["limits_from_the_model"]
            lines += [f"Limits from the model's margins (`feedforward.shaping_limits`): {m['max_velocity']:.2f} rad/s, "
                      f"{m['max_acceleration']:.2f} rad/s^2, {m['max_jerk']:.1f} rad/s^3 (a lean of "
                      f"{m['lean_per_acceleration']:.4f} rad per rad/s^2, the pendulum's unstable pole "
                      f"{m['unstable_pole']:.1f} 1/s). On the config's own rig, one start each:", ""]
        lines += ["| case | 2-98 % (s) | overshoot (rad) | max \\|beta\\| (rad) | max \\|u\\| (V) | error 4 s after (rad) | "
                  "largest error from 5.5 s (rad) | fault | goal met |", "|---|---|---|---|---|---|---|---|---|"]
        for name, c in r["cases"].items():
            lines.append(f"| {name} | {c['t_2_98_s'] if c['t_2_98_s'] is not None else '-'} | {c['overshoot_rad']} | "
                         f"{c['max_abs_beta_rad']} | "
                         f"{c['max_abs_u_v']} | {c['final_error_rad'] if c['final_error_rad'] is not None else '-'} | "
                         f"{c.get('settled_error_rad') if c.get('settled_error_rad') is not None else '-'} | "
                         f"{cell(c['fault'] or 'none')} | "
                         f"{'yes' if c['meets_goal'] else 'no'} |")
        g = r["shipped_on_rigs"]
        lines += ["", f"Goal: 2-98 % <= {r['goal']['t_2_98_s']} s, max |beta| < {r['goal']['max_abs_beta_rad']} rad, "
                  f"|u| <= {r['goal']['voltage']:g} V, within {r['goal']['final_error_rad']} rad from "
                  f"{r.get('settled_from_s', 5.5):g} s after the move starts."]
        if "starts" in g:
            lines += [f"The shipped shaping on {g['rigs']} rigs ({g['rig_seeds']}: plant {g['family']['plant']}, "
                      f"Coulomb friction and deadband {g['family']['arm_coulomb_and_deadband']}), {g['starts_per_rig']} "
                      f"starts each: {g['meets_goal']} rigs meet it at every start ({g['starts_meeting_goal']} of "
                      f"{g['starts']} starts); {g['falls']} falls.", "",
                      "| over every start | n | min | median | p95 | max |", "|---|---|---|---|---|---|"]
            for label, key in (("2-98 % (s)", "t_2_98_s"), ("max |beta| (rad)", "max_abs_beta_rad"),
                               ("max |u| (V)", "max_abs_u_v"), ("largest error from 5.5 s (rad)", "settled_error_rad")):
                d = g[key]
                if d:
                    lines.append(f"| {label.replace('|', chr(92) + '|')} | {d['n']} | {d['min']} | {d['p50']} | "
                                 f"{d['p95']} | {d['max']} |")
        lines.append("")
    lines += _issue20_side_by_side()
    rec = load("live_latency")
    if rec:
        r = rec["result"]
        lines += [*heading("## Loop latency while streaming to viewers (issue 12)", rec),
                  f"{r['rounds']} rounds of {r['seconds']:g} s each way, alternating, on {r['cores']} cores: latency p99 "
                  f"median {f(r['p99_us_plain_median'])} us with no live telemetry, {f(r['p99_us_live_median'])} us with "
                  f"a subscribed Foxglove client and UDP streaming; ratio {r['ratio_live_over_plain']} "
                  f"(goal <= {r['goal_ratio']}: {'met' if r['meets_goal'] else 'not met'}).", "",
                  "| live | p99 (us) | overruns | dropped | Foxglove messages | UDP samples |", "|---|---|---|---|---|---|"]
        for run_ in r["runs"]:
            lines.append(f"| {'yes' if run_['live'] else 'no'} | {f(run_['latency_us_p99'])} | {run_['overruns']} | "
                         f"{run_['dropped']} | {run_['foxglove_messages'] if run_['foxglove_messages'] is not None else '-'} | "
                         f"{run_['udp_samples'] if run_['udp_samples'] is not None else '-'} |")
        lines.append("")
    lines += _input_delay_section()
    lines += _host_stall_lines()
    lines += _issue23_sections()
    lines += _driver_latency_lines()
    lines += _commission_lines()
    for name, title in (("run_10min", "Ten minutes at 200 Hz (issues 3, 9, 23)"),
                        ("soak_1h", "One-hour soak with a random disturbance and encoder noise (issues 5, 9, 23)"),
                        ("run_10min_tolerant", "Ten minutes at 200 Hz, overrun fault after 50 late ticks in a row"),
                        ("soak_1h_tolerant", "One-hour soak, overrun fault after 50 late ticks in a row")):
        rec = load(name)
        if rec:
            r = rec["result"]
            rule = ("stall rule at its defaults" if "max_stall_s" in r and not r.get("max_consecutive_overruns")
                    else f"loop.max_consecutive_overruns {r.get('max_consecutive_overruns') or 3}")
            worst = r.get("latency_us_max_last_sample")
            lines += [*heading(f"## {title}", rec),
                      f"Exit code {r['exit_code']}; overrun rule: {rule}"
                      + (f"; the longest stall (tick lateness) up to the last status sample: {f(worst / 1e3)} ms"
                         if worst is not None else "") + ".", "",
                      "| ticks | telemetry rows | overruns (periods) | falls | fault | RSS after warm-up / last (KiB) | RSS growth (KiB) | latency p99 (us) |",
                      "|---|---|---|---|---|---|---|---|",
                      f"| {r['ticks']} | {r['telemetry_rows']} | {r['overruns']} | {r['falls']} | {cell(r['fault'] or 'none')} | "
                      f"{r['rss_kib_first_after_warmup']} / {r['rss_kib_last']} | {r['rss_growth_kib']} | {f(r['latency_us_p99'])} |", ""]
    lines += [f"Machine of the last render: {platform.machine()}, Python {platform.python_version()}.", ""]
    return "\n".join(lines)


def _identify_lines(rec: dict | None) -> list[str]:
    """benchmarks/identify_sim.py: the issue's goal rig over seeds, and rigs of the family."""
    if not rec:
        return []
    res = rec["result"]
    lines = [*heading("## identify on simulated rigs with the truth hidden (issues 10, 20)", rec),
             "goal: the issue's rig (10-20 % off Table 1 in five parameters, Coulomb 0.003 N m with stiction 1.4x, "
             "0.5 V deadband, amplifier gain 0.9 and offset +0.05 V, readings one tick late), a seed per plant; family: "
             "rigs drawn by hal/sim/family.py (six parameters 10-20 % off, stiction 1-1.5x along a Stribeck curve, gain "
             "0.85-1.0, offset within +/-0.05 V, deadbands that differ by direction, 0 or 1 tick late). The fit starts "
             "from Table 1 and sees the rig only through the driver. Median (p5-p95, max) of the absolute errors:", "",
             "| case | rigs | [A B] | Coulomb | stiction | deadband (V) | negative deadband (V) | gain | offset (V) | "
             "delay (periods) | held-out / floor | all four goals met | model_fits true | intervals holding the truth |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]

    def spread(d: dict, scale: float = 1.0, digits: int = 3, pct: bool = False) -> str:
        unit = " %" if pct else ""
        return (f"{d['median'] * scale:.{digits}f}{unit} ({d['p5'] * scale:.{digits}f}-{d['p95'] * scale:.{digits}f}, "
                f"{d['max'] * scale:.{digits}f})")

    for name, case in res["cases"].items():
        c = case["summary"]
        a = c["abs_scores"]
        held = c["intervals_holding_the_truth"]
        lines.append(f"| {name} | {c['of']} | {spread(a['ab_relative_error'], 100, 2, True)} | "
                     f"{spread(a['coulomb_relative_error'], 100, 1, True)} | {spread(a['stiction_relative_error'], 100, 1, True)} | "
                     f"{spread(a['deadband_error_v'])} | {spread(a['deadband_negative_error_v'])} | "
                     f"{spread(a['gain_relative_error'], 100, 1, True)} | {spread(a['offset_error_v'])} | "
                     f"{spread(a['delay_error_ticks'], 1, 2)} | {spread(a['held_out_over_floor'], 1, 2)} | "
                     f"{c['all_goals_met_on']} of {c['of']} | {c['model_fits_true']} of {c['of']} | "
                     f"{held['held']} of {held['of']} ({100 * held['fraction']:.0f} %) |")
    lines += ["", "Goals (issue 20, on the goal rig): [A B] within 3 %, Coulomb within 15 %, deadband within 0.1 V, gain "
              "within 5 %; over the family the nominal 95 % intervals hold the truth at least 90 % of the time. Per goal, "
              "the rigs within it:", ""]
    for name, case in res["cases"].items():
        g = case["summary"]["goals"]
        lines.append(f"- {name}: " + "; ".join(f"{k} {v['seeds_within']} of {v['of']} (worst {v['worst_abs']:.3g})"
                                             for k, v in g.items())
                     + f"; the design from the identified plant balances the true rig on "
                       f"{case['summary']['identified_design_balances']} of {case['summary']['of']}.")
    lines.append("")
    return lines


PROBE_WAITS = ("frozen_encoder_rigs_no_probe", "frozen_encoder_rigs", "frozen_encoder_rigs_probe_0.3",
               "frozen_encoder_rigs_probe_0.4", "frozen_encoder_rigs_seed3")


def _probe_wait_lines(recs: dict[str, dict | None], friction: dict | None) -> list[str]:
    """The breakaway probe's wait against detection (the frozen-encoder rigs records) and against
    the hold (the friction record's shipped-law cases with that wait)."""
    recs = {k: v for k, v in recs.items() if v}
    if not recs:
        return []
    from rip_daemon.config_sections import LimitsConfig  # the renderer imports the project anyway

    shipped_wait = LimitsConfig.__dataclass_fields__["stuck_arm_probe"].default
    holds: dict[float, list[float]] = {}
    if friction:
        shipped = [c for c in friction["result"]["cases"] if c["rig"] != "ideal plant"]
        for c in shipped:
            law = c["law"]
            wait = (0.0 if law.startswith("the shipped law without the breakaway probe") else
                    shipped_wait if law.startswith("the shipped config's law") else
                    float(law.rsplit("after ", 1)[1].split()[0]) if law.startswith("the shipped law, breakaway probe after")
                    else None)
            if wait is not None:
                holds.setdefault(wait, []).append(c["hold_error_rad"]["p95"])
    lines = ["### The breakaway probe's wait (`limits.stuck_arm_probe`)", "",
             "Frictional rigs of the family above, the seeds listed (one record a row, commands below), and the "
             "shipped frictional law's hold on the friction benchmark's ten rigs (p95 over 10 starts, the range "
             f"over the rigs and its median; `python benchmarks/friction_compensation.py`). Shipped: "
             f"{shipped_wait:g} s; seed 3's set was drawn after it was chosen on the first two.", "",
             "| wait (s) | seeds | freezes within 0.3 s | within 0.5 s | latest (s) | false trips | ramps a balanced "
             "minute | hold p95 (rad) | record |", "|---|---|---|---|---|---|---|---|---|"]
    for name, rec in recs.items():
        fam = rec["result"]["frictional"]
        wait = fam["limits"]["stuck_arm_probe_s"]
        d = fam["detection_summary"]
        hold = holds.get(wait)
        hold_text = f"{min(hold):.3f}-{max(hold):.3f} (median {statistics.median(hold):.3f})" if hold else "-"
        seeds = ", ".join(str(x) for x in rec["result"]["seeds"])
        lines.append(f"| {wait:g} | {seeds} | {d['within_0.3_s']} of {d['freezes']} ({f(d['share_within_0.3_s'], 2)}) | "
                     f"{d['within_0.5_s']} | {f(d['detected_after_s']['max'], 3)} | {fam['false_trips']} | "
                     f"{fam.get('stuck_arm_probes_per_balanced_minute', '-')} | {hold_text} | "
                     f"`{rec['command']}` ({rec['git']}) |")
    return lines + [""]


def _frozen_rigs_section(rec: dict | None, old: bool = False) -> list[str]:
    """The frozen-encoder rules over the rig families: false trips, the detection distributions
    (`old`: the same rigs under the count rule as it was before issue 20, to compare)."""
    if not rec:
        return []
    r = rec["result"]
    if old:
        title = "### The same rigs under the old count rule (no allowance for a stuck arm)" + (
            ", margin runs" if r["freeze_moments_per_rig"] == 0 else "")
        lines = [title, "", f"`{rec['command']}` ({rec['finished']}, {rec['git']})", ""]
    else:
        lines = [*heading("## Frozen pendulum encoder on rig families: false trips and detection (issue 20)", rec)]

    def dist(d: dict) -> str:
        return "-" if not d.get("n") else f"{f(d['p50'], 3)} / {f(d['p80'], 3)} / {f(d['p95'], 3)} / {f(d['max'], 3)}"

    lines += [f"Frictional rigs: {r['frictional']['config']}'s law on rigs within +/-10 % of its plant, arm Coulomb "
             "friction and deadband within +/-40 % of its sim's, stiction 1-1.5x Coulomb; ideal rigs: "
             f"{r['ideal']['config']}'s plain LQR on plants within +/-10 %, no friction. {r['rigs_per_seed']} rigs per "
             f"seed, each through {r['schedule_s']:g} s of holds and 0.5 rad steps (and "
             f"{r['margin_minutes_per_rig']:g} simulated minutes of the same for the margin), "
             f"{r['freeze_moments_per_rig']} pendulum-encoder freeze moments per rig drawn in 1-29 s, and both "
             "encoders frozen at the first of them. Latency: p50 / p80 / p95 / max (s) after the freeze. "
             "Goal: no false trip; at least 80 % of freezes within 0.3 s and every one within 0.5 s."
             + (f" Breakaway ramps (`limits.stuck_arm_probe`) on the frictional rigs: {r['frictional']['stuck_arm_probes']}"
                f" in {r['frictional']['balanced_h']} h of balancing with working encoders, "
                f"{r['frictional']['stuck_arm_probes_per_balanced_minute']} a minute."
                if "stuck_arm_probes" in r["frictional"] else ""), "",
             "| family | seed | false trips | balanced (h) | count held (s) | both held (s) | freezes | latency (s) "
             "| within 0.3 s | within 0.5 s | by model / count / stuck-arm limit | after the arm's count moved (s) "
             "| all before the fall limit | both frozen: latency (s) |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name in ("frictional", "ideal"):
        fam = r[name]
        for s in [*fam["by_seed"], None]:
            src = s or fam
            d = src["detection_summary"]
            b = src["both_frozen_summary"]
            rule = d["by_rule"]
            lines.append(
                f"| {name} | {s['seed'] if s else 'all'} | {src['false_trips']} | {src['balanced_h']} | "
                f"{f(src['longest_hold_s'], 3)} | {f(src['longest_both_held_s'], 3)} | {d['freezes']} | "
                f"{dist(d['detected_after_s'])} | {d['within_0.3_s']} ({f(d['share_within_0.3_s'], 2)}) | "
                f"{d['within_0.5_s']} | {rule['model']} / {rule['count']} / {rule['stuck-arm limit']} | "
                f"{dist(d['detected_after_the_arm_moved_s'])} | {d['all_before_the_fall_limit']} | "
                f"{dist(b['detected_after_s'])} |")
    for name in ("frictional", "ideal"):
        late = r[name]["detection_summary"]["later_than_0.5_s"]
        if late:
            lines += ["", f"{name.capitalize()} freezes caught later than 0.5 s (rig, moment: caught after; the arm's "
                      "count first changed after; true \\|beta\\| then; the motor's largest \\|V\\| before):", ""]
            lines += [f"- rig {c['rig']}, {c['at']} s: {f(c['detected_after_s'], 3)} s; "
                      f"{f(c['arm_count_changed_after_s'], 3)} s; {f(c['true_abs_beta_at_detection'], 3)} rad; "
                      f"{f(c['motor_abs_V_max_before_detection'], 2)} V" for c in late]
    return lines + [""]


# Issue 20's before/after runs of the swing-up and shaping benchmarks: each a record in
# docs/benchmarks/; seeds 2026 and 11 are the ones looked at while changing the code, 4242 and 23
# were not.
# before: benchmarks/configs/show-sim-fixed-compensation.yaml (the show config with fixed friction
# amplitudes); after: config/show-sim.yaml as shipped (the compensation learns them)
SIDE_BY_SIDE = {
    "swing_up": (("fixed compensation, seed 2026", "swing_up_before"), ("shipped, seed 2026", "swing_up"),
                 ("fixed compensation, seed 4242 (held out)", "swing_up_before_seed4242"),
                 ("shipped, seed 4242 (held out)", "swing_up_seed4242")),
    "shaping": (("fixed compensation, seed 11", "shaping_before"), ("shipped, seed 11", "shaping"),
                ("fixed compensation, seed 23, 20 rigs (held out)", "shaping_before_seed23"),
                ("shipped, seed 23, 20 rigs (held out)", "shaping_seed23")),
}


def _issue20_side_by_side() -> list[str]:
    """The before/after tables of issue 20 section 4, from the records that exist."""
    lines: list[str] = []
    rows = [(label, load(name)) for label, name in SIDE_BY_SIDE["swing_up"]]
    rows = [(label, rec) for label, rec in rows if rec and "rigs" in rec["result"]]
    if rows:
        lines += ["## Issue 20 section 4: swing-up before and after, shipped show config", "",
                  "| run | command (git) | caught within 5 s and kept | balanced by 12 s | swing-up median (s) | "
                  "p5-p95 (s) | never caught | fell after a catch |", "|---|---|---|---|---|---|---|---|"]
        for label, rec in rows:
            r = rec["result"]
            d = r["swing_up_s"] or {}
            fell = sum(v for k, v in r["outcomes"].items() if k.startswith("fell"))
            lines.append(f"| {label} | `{rec['command']}` ({rec['git']}) | {r['caught_and_kept']} of {r['rigs']} | "
                         f"{r['balanced_by_12s']} | {d.get('p50', '-')} | {d.get('p5', '-')}-{d.get('p95', '-')} | "
                         f"{r['outcomes'].get('never caught', 0)} | {fell} |")
        lines.append("")
    rows = [(label, load(name)) for label, name in SIDE_BY_SIDE["shaping"]]
    rows = [(label, rec) for label, rec in rows if rec and "starts" in rec["result"]["shipped_on_rigs"]]
    if rows:
        lines += ["## Issue 20 section 4: the shipped 2 pi move on rigs, before and after", "",
                  "| run | command (git) | shaping | rigs meeting every goal at every start | starts | "
                  "2-98 % max (s) | max \\|beta\\| max (rad) | error from 5.5 s: median, p95, max (rad) |",
                  "|---|---|---|---|---|---|---|---|"]
        for label, rec in rows:
            g = rec["result"]["shipped_on_rigs"]
            shaped = [k for k in rec["result"]["cases"] if k.endswith("fed forward (shipped)")]
            e = g["settled_error_rad"]
            lines.append(f"| {label} | `{rec['command']}` ({rec['git']}) | {shaped[0].split(', fed')[0] if shaped else '-'} | "
                         f"{g['meets_goal']} of {g['rigs']} | {g['starts_meeting_goal']} of {g['starts']} | "
                         f"{g['t_2_98_s']['max']} | {g['max_abs_beta_rad']['max']} | {e['p50']}, {e['p95']}, {e['max']} |")
        lines.append("")
    return lines


def _input_delay_section() -> list[str]:
    """benchmarks/input_delay.py: each design on the sim with each delay, and its margins there."""
    rec = load("input_delay")
    if not rec:
        return []
    r = rec["result"]

    def mrad(d: dict) -> str:
        return "-" if d["median"] is None else f"{d['median'] * 1e3:.0f} ({d['min'] * 1e3:.0f}-{d['max'] * 1e3:.0f})"

    lines = [*heading("## A write that lands late: the design with and without the delay (issue 23)", rec),
             f"config/paper-sim.yaml on the lockstep sim, its writes `driver.sim.io_delay_s` late (the fraction of a "
             f"period) and its readings `delay_ticks` late (the whole periods). Designs: blind (today's, "
             f"`controller.input_delay_s` 0), aware (`input_delay_s` = the rig's delay), sampled (1 us: the sampled-data "
             f"LQR with no delay to speak of). {len(r['seeds'])} starts (seeds {r['seeds'][0]}-{r['seeds'][-1]}: "
             f"|beta| 0.02-0.15 rad, |alpha| up to 0.3 rad) and a push on the pendulum at {r['push']['at_s']:g} s "
             f"(2-4 mN m for {r['push']['duration_s'] * 1e3:.0f} ms). Median (min-max) over the starts, in mrad; the "
             f"hold error is the largest true |alpha| over the last {r['hold_window_s']:g} s of {r['seconds']:g} s, over "
             f"the runs that did not end early. Margins of each design on the plant with the delay (broken at the plant "
             f"input; the delay margin is what is left on top of the rig's delay). limits.frozen_time "
             f"{r['frozen_time_s']:g} s, so that what is measured is the control.", "",
             "| delay (periods) | design | hold error | max \\|beta\\| after the push | max \\|alpha\\| after the push | "
             "ended early | delay margin left (periods) | phase margin (deg) | gain margin |",
             "|---|---|---|---|---|---|---|---|---|"]
    for c in r["cases"]:
        for name, v in c["designs"].items():
            m = v["margins_on_the_rig"]
            lines.append(f"| {c['delay_periods']:g} | {name} | {mrad(v['hold_error_rad'])} | "
                         f"{mrad(v['push_max_abs_beta_rad'])} | {mrad(v['push_max_abs_alpha_rad'])} | "
                         f"{v['ended_early']}/{len(r['seeds'])} | {m['delay_margin_periods']:.2f} | "
                         f"{m['phase_margin_deg']:.1f} | x{m['gain_margin_lower']:.3f} to x{m['gain_margin_upper']:.2f} |")
    lines += ["", "Paired by seed (the same start and push), the aware design's max |beta| after the push "
              "against the blind one's, on the runs both finished: " + "; ".join(
                  f"{c['delay_periods']:g} periods: lower on {_paired_lower(c)}" for c in r["cases"]
                  if "aware" in c["designs"]) + ".", ""]
    other = load("input_delay_other_seeds")
    if other:
        o = other["result"]
        lines += [f"The same on seeds {o['seeds'][0]}-{o['seeds'][-1]} (`{other['command']}`, {other['finished']}, "
                  f"{other['git']}): max |beta| after the push, blind / aware, and runs ended early:", "",
                  "| delay (periods) | blind | aware | ended early, blind / aware |", "|---|---|---|---|"]
        for c in o["cases"]:
            d = c["designs"]
            if "aware" in d:
                lines.append(f"| {c['delay_periods']:g} | {mrad(d['blind']['push_max_abs_beta_rad'])} | "
                             f"{mrad(d['aware']['push_max_abs_beta_rad'])} | {d['blind']['ended_early']} / "
                             f"{d['aware']['ended_early']} |")
        lines.append("")
    shipped = load("input_delay_default_limits")
    if shipped:
        s = shipped["result"]
        lines += [f"With limits.frozen_time at the shipped {s['frozen_time_s']:g} s (`{shipped['command']}`, "
                  f"{shipped['finished']}, {shipped['git']}), the runs that ended early, by kind of fault (a "
                  f"frozen-encoder fault here is a false trip: the sim's encoders work; issue 20 section 5):", "",
                  "| delay (periods) | blind | aware | sampled |", "|---|---|---|---|"]
        for c in s["cases"]:
            d = c["designs"]
            lines.append(f"| {c['delay_periods']:g} | " + " | ".join(
                (", ".join(f"{k} {n}" for k, n in d[name]["fault_kinds"].items()) or "none") if name in d else "-"
                for name in ("blind", "aware", "sampled")) + " |")
        lines.append("")
    return lines


def _paired_lower(case: dict) -> str:
    """"k of n": the seeds on which the aware design's max |beta| after the push is below the blind one's."""
    aware = case["designs"]["aware"].get("per_seed_push_max_abs_beta_rad")
    blind = case["designs"]["blind"].get("per_seed_push_max_abs_beta_rad")
    if aware is None or blind is None:
        return "-"
    pairs = [(a, b) for a, b in zip(aware, blind) if a is not None and b is not None]
    return f"{sum(a < b for a, b in pairs)} of {len(pairs)}"


def _host_stall_lines() -> list[str]:
    """Host stalls (issue 23 section 2): the SIGSTOP goals and the observer over a stall."""
    rec = load("host_stall")
    if not rec:
        return []
    r = rec["result"]
    rt, v = r["realtime"], r["virtual"]
    lines = [*heading("## Host stalls: SIGSTOP on the real-time sim, the observer over a stall (issue 23)", rec),
             f"Real time, {rt['long_total']} daemons (seeds in the JSON), on a {r['machine']}, load average "
             f"{r['loadavg_1min_before_after'][0]} before, {r['loadavg_1min_before_after'][1]} after: "
             f"40 ms stops (as timed: median {f(rt['short_stops_ms']['median'])} ms, {f(rt['short_stops_ms']['min'])}-"
             f"{f(rt['short_stops_ms']['max'])}) ridden out {rt['short_ridden_out']} of {rt['short_total']} (still balancing, "
             f"no fault, the simulated motor driven on the first tick after); 1.5 s stops ended in the stall fault with 0 V on "
             f"the simulated motor at the first tick after them in {rt['long_faulted_at_0v']} of {rt['long_total']}. "
             f"Goals: {'met' if r['targets']['met'] else 'NOT met'}.", "",
             f"Virtual clock, {v['seeds'][1] - v['seeds'][0] + 1} seeded initial leans with encoder noise (0.0005 rad), the "
             f"rate-estimate error |estimate - truth| on the first tick after the stall, median (min-max), rad/s; "
             f"loop.max_stall_s {f(v['max_stall_s'], 4)} s (ln 2 / {f(v['unstable_pole'], 2)} 1/s):", "",
             "| when | stall | beta_dot propagated | beta_dot stepped once | alpha_dot propagated | alpha_dot stepped once |",
             "|---|---|---|---|---|---|"]
    for when, rows in v["rate_error_first_tick_rad_s"].items():
        for stall, row in rows.items():
            cells = []
            for key in ("beta_dot_error", "alpha_dot_error"):
                for how in ("propagated", "stepped_once"):
                    e = row[how][key]
                    cells.append(f"{f(e['median'], 3)} ({f(e['min'], 3)}-{f(e['max'], 3)})")
            lines.append(f"| {when} | {stall} | " + " | ".join(cells) + " |")
    lines += ["", "Stalls ridden out (no fault) by length, on the virtual clock: "
              + ", ".join(f"{k} {x['ridden_out']}/{x['of']}" for k, x in v["ridden_out"].items()) + "."]
    if "ridden_out_without_the_length_limit" in v:
        lines += ["Without the length limit (loop.max_stall_s 10 s, the state check and the fall limit alone): "
                  + ", ".join(f"{k} {x['ridden_out']}/{x['of']}"
                              + (" (" + ", ".join(f"{n} {kind}" for kind, n in x["faults"].items()) + ")" if x["faults"] else "")
                              for k, x in v["ridden_out_without_the_length_limit"].items()) + "."]
    lines.append("")
    return lines


def _issue23_sections() -> list[str]:
    """Plans off the tick (compute on catch and move ticks) and the loop process's memory."""
    lines: list[str] = []
    rec = load("plan_ticks")
    if rec:
        r = rec["result"]
        lines += [*heading("## Compute on the ticks of a catch and of a move (issue 23)", rec),
                  f"Real-time sim, {len(r['seeds'])} seeds (a catch with a bring-back and three moves each), "
                  "plans off the tick (the daemon's worker) and on it (as before), alternated. Pooled over the seeds, us.", "",
                  "| plans | catch ticks compute p50 / p99 / max | move ticks compute p50 / p99 / max | "
                  "all ticks compute p50 / p99 | catch / move / all ticks without the sim plant, p99 | move ticks busy p99 |",
                  "|---|---|---|---|---|---|"]
        for name in ("off_tick", "on_tick"):
            d = r[name]
            c, m, a = d["catch_compute_us"], d["move_compute_us"], d["all_compute_us"]
            lines.append(f"| {name.replace('_', ' ')} | {f(c['p50'])} / {f(c['p99'])} / {f(c['max'])} | "
                         f"{f(m['p50'])} / {f(m['p99'])} / {f(m['max'])} | {f(a['p50'])} / {f(a['p99'])} | "
                         f"{f(d['catch_compute_without_plant_us']['p99'])} / {f(d['move_compute_without_plant_us']['p99'])} / "
                         f"{f(d['all_compute_without_plant_us']['p99'])} | {f(d['move_busy_us']['p99'])} |")
        off = r["off_tick"]
        waits = sorted(off["move_plan_ticks"] + [w for w in off["catch_plan_ticks"] if w is not None])
        lines += ["", f"Plans off the tick were taken {waits[0] if waits else '-'} to {waits[-1] if waits else '-'} "
                  f"ticks after the tick that asked (1: the next tick, as in lockstep), over {len(waits)} catches and moves."]
        ratio = lambda d, key: d[key]["p99"] / d["all_compute_us"]["p99"]  # noqa: E731 - against this run's own load
        lines += ["", "Compute p99 over the all-ticks p99 of the same run (the load moves both): catch ticks "
                  f"{ratio(off, 'catch_compute_us'):.2f}x, move ticks {ratio(off, 'move_compute_us'):.2f}x off the tick; "
                  f"{ratio(r['on_tick'], 'catch_compute_us'):.2f}x and {ratio(r['on_tick'], 'move_compute_us'):.2f}x on it."]
        lines += ["", f"Target: compute p99 <= {r['target']['compute_p99_us_at_most']:g} us on catch and move ticks, "
                  f"plans off the tick: {'met' if r['target']['met'] else 'NOT met'}. Compute includes the sim driver's "
                  "plant integration (a rig's device I/O); busy is the tick plus its services (the socket's move).", ""]
    rec = load("process_memory")
    if rec:
        r = rec["result"]
        s = r["summary"]
        lines += [*heading("## The running daemon's memory (issue 23)", rec),
                  "`rip-daemon start` on the real-time sim with mlockall, after a shaped move; /proc/PID/status, MiB "
                  "(median, min-max over the rounds).", "",
                  "| daemon | VmRSS | VmLck | scipy mapped |", "|---|---|---|---|"]
        rows = [("this commit", s, r["runs"])]
        if r.get("baseline"):
            rows.append((f"{r['baseline']['commit']} (before)", r["baseline"]["summary"], r["baseline"]["runs"]))
        for label, summ, runs in rows:
            rss, lck = summ["VmRSS_mib"], summ["VmLck_mib"]
            lines.append(f"| {label} | {f(rss['median'])} ({f(rss['min'])}-{f(rss['max'])}) | "
                         f"{f(lck['median'])} ({f(lck['min'])}-{f(lck['max'])}) | "
                         f"{any(x.get('scipy_mapped') for x in runs)} |")
        lines += ["", f"Target: VmRSS <= {r['target']['VmRSS_mib_at_most']:g} MiB with mlockall "
                  f"(applied: {r['target']['with_mlockall']}): {'met' if r['target']['met'] else 'NOT met'}.", ""]
    return lines


def _driver_latency_lines() -> list[str]:
    """benchmarks/driver_latency.py: both hardware drivers against devices that answer late."""
    rec = load("driver_latency")
    if not rec:
        return []
    r = rec["result"]

    def spread(d: dict | None, digits: int = 2) -> str:
        return _spread(d, f"{{:.{digits}f}}")

    m = r["machine"]
    lines = [*heading("## Hardware drivers against devices that answer late (issue 23)", rec),
             f"{r['rounds']} rounds of {r['duration_s']:g} s of the paper's schedule in real time, the cases alternated "
             f"within each round; {m['cpus']} CPUs, load average {m['loadavg_1min']['before']} before, "
             f"{m['loadavg_1min']['after']} after. Median (min-max) over the rounds.", "",
             "| case | runs | refused at open | faulted | late ticks (%) | periods missed (%) | tick I/O p99 (us) | "
             "tick I/O p99 / period |", "|---|---|---|---|---|---|---|---|"]
    for name, d in r["summary"].items():
        lines.append(f"| {name} | {d['runs']} | {d['refused_or_failed']} | {d['faulted']} | "
                     f"{spread(d.get('late_ticks_pct'))} | {spread(d.get('periods_missed_pct'))} | "
                     f"{spread(d.get('io_p99_us'), 0)} | {spread(d.get('io_p99_share_of_period'))} |")
    lines += ["", "Goals: the RoboClaw answering in 1.2-1.8 ms balances every run with at most 1 % of ticks late; "
              "the QNET with 1 ms added to every gRPC call misses at most 1 % of periods, and with 0.5 ms added keeps a "
              "tick's I/O within 50 % of the period at p99. The 0 ms cases are this machine's own cost.", ""]
    more = load("driver_latency_roboclaw_10")   # the RoboClaw cases alone, more rounds
    if more:
        lines += [f"The RoboClaw cases alone, `{more['command']}` ({more['finished']}, {more['git']}):", "",
                  "| case | runs | faulted | late ticks (%) | missed readings (%) | unacknowledged writes (%) | "
                  "tick I/O p99 / period |", "|---|---|---|---|---|---|---|"]
        for name, d in more["result"]["summary"].items():
            lines.append(f"| {name} | {d['runs']} | {d['faulted']} | {spread(d.get('late_ticks_pct'))} | "
                         f"{spread(d.get('missed_readings_pct'))} | {spread(d.get('unacknowledged_writes_pct'))} | "
                         f"{spread(d.get('io_p99_share_of_period'))} |")
    earlier = load("driver_latency_3a07d2e")   # an earlier run, same link code, that faulted
    if earlier:
        case = earlier["result"]["runs"]["roboclaw_1.2-1.8ms"]
        faults = [run["fault"] for run in case if run.get("fault")]
        unacknowledged = sum(1 for fault in faults if "0 V attempted, not acknowledged" in fault)
        lines += ["", f"An earlier run, `{earlier['command']}` ({earlier['finished']}, {earlier['git']}: the same link "
                  f"code, the loop without the spin), faulted {len(faults)} of {len(case)} RoboClaw runs at 1.2-1.8 ms, "
                  "each on three missed replies or acknowledgements in a row (max_failed_ticks 3): nothing valid came "
                  "back from the emulator (SCHED_FIFO 90, its own process) for three ticks, at least 10 ms"
                  + (f", and in {unacknowledged} of them the 0 V sent on the fault was not acknowledged either (the "
                     "emulator still silent; on a rig the RoboClaw's own serial timeout stops the motor)"
                     if unacknowledged else "") + ". What "
                  "stalled it (that process, the pty, the VM) was not traced, so the goal is met on the later runs "
                  "above and not shown to hold whatever the machine does.", ""]
    return lines


def _commission_lines() -> list[str]:
    """benchmarks/commission.py: the paper's config against the commissioned one on rigs nobody tuned for."""
    rec = load("commission")
    if not rec:
        return []
    r = rec["result"]

    def spread(d: dict | None, digits: int = 3) -> str:
        return _spread(d, f"{{:.{digits}f}}")

    lines = [*heading("## From Table 1 to a tuned config: `commission` on rigs nobody tuned for (issue 21)", rec),
             f"{r['rigs']} rigs (seed {r['seed']}: 10-20 % off Table 1, pendulum damping 5e-5 to 1e-4, Coulomb friction "
             "and deadband within +/-30 % of 0.003 N m and 0.65 V, stiction 1.2-1.5x, amplifier gain 0.9 with an offset "
             f"within +/-0.05 V, readings one tick late), the check with {r['samples']} samples. Both configs on the same "
             "rig from the same starts, measured on the sim's true state. Per rig its worst start; median (min-max) over "
             "the rigs.", "",
             "| config | rigs | rigs where a start fell | worst hold error 6-7 s after a 1 rad step, rigs that held (rad) | "
             "worst max \\|beta\\| (rad) | rigs where a start was never caught | slowest swing-up, rigs that caught (s) | "
             "rigs holding within 0.015 rad | rigs swinging up within 5 s | balanced fraction of the starts |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for key, label in (("paper", "the paper's gains (Table 1)"), ("commissioned", "commissioned")):
        d = r[key]
        lines.append(f"| {label} | {d['rigs']} | {d.get('rigs_with_a_start_that_fell', '-')} | "
                     f"{spread(d['worst_hold_error_rad'])} | {spread(d['worst_max_abs_beta_rad'])} | "
                     f"{d.get('rigs_with_a_start_never_caught', '-')} | {spread(d['slowest_swing_up_s'], 2)} | "
                     f"{d['rigs_holding_within_goal']} | {d['rigs_swinging_up_within_goal']} | "
                     f"{f(d['balanced_fraction'], 2)} |")
    failed = [e for e in r["per_rig"] if e.get("commissioned") is None]
    lines += ["", f"Rig time of the command's experiments (--no-verify), s: {spread(r['rig_time_s'], 1)}. "
              f"Rigs the command refused (no trustworthy design, exit 5, or another exit): {len(failed)}"
              + ("" if not failed else " (" + "; ".join(f"rig {e['index']}: {cell(' '.join(e['commission_error'].get('error', [])))}"
                                                          for e in failed) + ")") + ".", ""]
    starts = [(e["index"], (e.get("identified") or (e.get("commission_error") or {}).get("identified") or {}).get("starts"))
              for e in r["per_rig"]]
    restarted = [(i, s) for i, s in starts if s and len(s) > 1]
    if restarted:
        from rip_daemon.identify.fit import RESTART_ABOVE

        lines += [f"identify's fit started again (its first ended above {RESTART_ABOVE:g} times the readings' floor) on "
                  + "; ".join(f"rig {i}: " + ", ".join(f"{1e3 * x['fit_rms']:.2f}" + (" (kept)" if x["chosen"] else "")
                                                      for x in s) for i, s in restarted)
                  + " mrad fitted RMS, from each start in turn.", ""]
    fractions = [f"rig {e['index']} {f(e['check_fraction'], 2)}" for e in r["per_rig"] if "check_fraction" in e]
    if fractions:
        lines += [f"The check's passed fraction on the commissioned rigs ({r['samples']} samples each): "
                  + ", ".join(fractions) + ".", ""]
    lines += [_commission_starts_line("Over every start of the commissioned rigs", r), ""]
    law = load("commission_0848480")   # before the shipped frictional law replaced integral action
    if law:
        lr = law["result"]
        holds = {e["index"]: max(e["commissioned"]["hold_error_rad"]) for e in lr["per_rig"] if e.get("commissioned")}
        lines += [f"Before commission designed the shipped frictional law (learnt amplitudes, rest threshold) in place "
                  f"of integral action beside the feedforward, `{law['command']}` ({law['finished']}, {law['git']}), "
                  f"the same rigs: commissioned {lr['commissioned']['rigs']} of {lr['rigs']}, "
                  f"{lr['commissioned']['rigs_holding_within_goal']} of them within 0.015 rad at every start; the worst "
                  "start's hold error by rig: " + ", ".join(f"rig {i} {f(h, 3)}" for i, h in sorted(holds.items()))
                  + " rad. " + _commission_starts_line("Over every start", lr), ""]
    earlier = load("commission_e71c17a")   # before the joint draws and the fit's restarts
    if earlier:
        er = earlier["result"]
        lines += [f"Before the check drew rigs jointly from identify's covariance and the fit started again when it "
                  f"ended short, `{earlier['command']}` ({earlier['finished']}, {earlier['git']}), the same rigs: "
                  f"commissioned {er['commissioned']['rigs']} of {er['rigs']}, "
                  f"{er['commissioned']['rigs_holding_within_goal']} of them within 0.015 rad; refused "
                  + "; ".join(f"rig {e['index']}: {cell(' '.join(e['commission_error'].get('error', [])))[:160]}..."
                              for e in er["per_rig"] if e.get("commissioned") is None) + ".", ""]
    return lines


def _commission_starts_line(lead: str, r: dict) -> str:
    """The hold error 6-7 s after the step pooled over every start of every commissioned rig."""
    errors = sorted(x for e in r["per_rig"] if e.get("commissioned") for x in e["commissioned"]["hold_error_rad"]
                    if x is not None)
    if not errors:
        return ""
    within = sum(x <= 0.015 for x in errors)
    return (f"{lead} ({len(errors)}), the hold error 6-7 s after the step: median {statistics.median(errors):.4f} rad, "
            f"the largest {errors[-1]:.4f} rad, {within} of {len(errors)} within 0.015 rad.")


def _driver_summary(result: dict) -> dict:
    """The headline fields of each driver's run (the JSON file has everything)."""
    keep = ("mode", "realtime", "fell", "fault", "ticks", "overruns", "io_us", "io_us_per_tick", "read_us", "write_us",
            "bytes_per_tick", "wire_share_of_period", "io_share_of_period_p99", "link", "max_failed_ticks")
    out = {}
    for name in ("roboclaw", "qnet"):
        r = result.get(name) or {}
        out[name] = {k: v for k, v in r.items() if k in keep}
    return out


def _spread(s: dict | None, fmt: str) -> str:
    """median (min-max), or - when no run has the figure."""
    return "-" if s is None else f"{fmt.format(s['median'])} ({fmt.format(s['min'])}-{fmt.format(s['max'])})"


def friction_lines(r: dict, full: bool) -> list[str]:
    """benchmarks/friction_compensation.py's record: the setting, one row a law, one row a law and rig."""
    from statistics import median

    g = r["goal"]
    cases = r["cases"]
    ideal = next(c for c in cases if c["rig"] == "ideal plant" and c["law"] == "plain LQR")
    fast = next((c for c in cases if c["rig"] == "ideal plant" and c["law"] != "plain LQR"), None)
    e = ideal["hold_error_rad"]
    lines = [f"`{r['config']}`'s controller (the law varied as named) after a 1 rad step at t = 0, on each rig from "
             f"{len(r['seeds'])} seeded starts (angles within 0.02 rad, rates within 0.05 rad/s; seeds and starts in "
             f"the JSON), lockstep sim, {r['encoder_counts_per_rev']}-count encoders: one count is "
             f"{1000 * r['count_rad']:.2f} mrad, so the goal's {g['p95_hold_error_rad']} rad is "
             f"{g['p95_hold_error_rad'] / r['count_rad']:.1f} counts. Hold error: the largest true arm error "
             f"{r['hold_window_s'][0]:g}-{r['hold_window_s'][1]:g} s after the step; while holding "
             f"({r['chatter_window_s'][0]:g}-{r['chatter_window_s'][1]:g} s) the RMS of the motor's voltage (the part "
             f"beyond the rig's deadband, from the simulated amplifier) and its sign reversals a second. Frozen-encoder "
             f"rules: {r['frozen_rules']} (their faults; the breakaway probe runs as configured; issue 20 section 5 is another part).", "",
             f"The ideal plant (no friction, no deadband, the paper's LQR), the same starts: hold error median "
             f"{e['median']:.4f}, p95 {e['p95']:.4f} rad (at most {e['max']:.4f}), max |beta| "
             f"{ideal['max_abs_beta_rad']['max']:.3f} rad, motor RMS {_spread(ideal['rms_beyond_deadband_v'], '{:.3f}')} V, "
             f"{_spread(ideal['motor_reversals_per_s'], '{:.0f}')} reversals/s. Goals: p95 of the hold error <= "
             f"{g['p95_hold_error_rad']} rad, every run's max |beta| <= {g['max_abs_beta_rad']} rad, no fault (hold); "
             f"median RMS <= {g['rms_beyond_deadband_v_max']:.3f} V (twice the ideal plant's median) and median "
             f"reversals <= {g['motor_reversals_per_s_max']:g}/s (the ideal plant's) (chatter).", ""]
    if fast is not None:
        f = fast["hold_error_rad"]
        lines += [f"The ideal plant with the observer's poles moved ({fast['law']}; not a goal's reference): hold "
                  f"error median {f['median']:.4f}, p95 {f['p95']:.4f} rad (at most {f['max']:.4f}), motor RMS "
                  f"{_spread(fast['rms_beyond_deadband_v'], '{:.3f}')} V, "
                  f"{_spread(fast['motor_reversals_per_s'], '{:.0f}')} reversals/s (against the paper's observer's above: "
                  f"what the observer's lag costs the quantised hold).", ""]
    lines += ["| law | rigs meeting the hold goal | p95 hold error over the rigs (rad) | max \\|beta\\| (rad) | "
             "RMS beyond the deadband, the rigs' medians (V) | motor reversals/s, the rigs' medians | sliding fraction | "
             "rigs meeting the chatter goal | faults |", "|---|---|---|---|---|---|---|---|---|"]
    laws = list(dict.fromkeys(c["law"] for c in cases if c["rig"] != "ideal plant"))
    for law in laws:
        mine = [c for c in cases if c["law"] == law and c["rig"] != "ideal plant"]
        p95 = [c["hold_error_rad"]["p95"] for c in mine if c["hold_error_rad"]]
        rms = [c["rms_beyond_deadband_v"]["median"] for c in mine if c["rms_beyond_deadband_v"]]
        rev = [c["motor_reversals_per_s"]["median"] for c in mine if c["motor_reversals_per_s"]]
        sl = [c["sliding_fraction"]["median"] for c in mine if c.get("sliding_fraction")]
        beta = max(c["max_abs_beta_rad"]["max"] for c in mine)
        row = (f"{min(p95):.3f}-{max(p95):.3f} (median {median(p95):.3f}) | {beta:.3f} | {median(rms):.2f} "
               f"({min(rms):.2f}-{max(rms):.2f}) | {median(rev):.0f} ({min(rev):.0f}-{max(rev):.0f}) | {median(sl):.2f} "
               f"({min(sl):.2f}-{max(sl):.2f})") if p95 else f"- | {beta:.3f} | - | - | -"
        lines.append(f"| {law} | {sum(c['hold_goal_met'] for c in mine)}/{len(mine)} | {row} | "
                     f"{sum(c['chatter_goal_met'] for c in mine)}/{len(mine)} | {sum(c['faults'] for c in mine)} |")
    lines.append("")
    if full:
        lines += ["Every law on every rig (median, p95 and min-max over the starts):", "",
                  "| law | rig | hold error: median, p95 (min-max) (rad) | max \\|beta\\| (rad) | RMS beyond the deadband (V) | "
                  "motor reversals/s | written reversals/s | faults | hold goal | chatter goal |",
                  "|---|---|---|---|---|---|---|---|---|---|"]
        for c in cases:
            if c["rig"] == "ideal plant":
                continue
            e = c["hold_error_rad"]
            es = "-" if e is None else f"{e['median']:.3f}, {e['p95']:.3f} ({e['min']:.3f}-{e['max']:.3f})"
            w = c["written_reversals_per_s"]
            lines.append(f"| {c['law']} | {c['rig']} | {es} | {c['max_abs_beta_rad']['max']:.3f} | "
                         f"{_spread(c['rms_beyond_deadband_v'], '{:.2f}')} | {_spread(c['motor_reversals_per_s'], '{:.0f}')} | "
                         f"{'-' if w is None else format(w['median'], '.0f')} | {c['faults']} | "
                         f"{goal_cell(c['hold_goal_met'])} | {goal_cell(c.get('chatter_goal_met'))} |")
        lines.append("")
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--long", action="store_true")
    ap.add_argument("--render-only", action="store_true")
    ap.add_argument("--only", nargs="*", help="run just these (names: " + ", ".join([*SHORT, *LONG]) + ")")
    args = ap.parse_args()
    if not args.render_only:
        todo = {**SHORT, **(LONG if args.long else {})}
        if args.only:
            todo = {k: v for k, v in {**SHORT, **LONG}.items() if k in args.only}
        for name, cmd in todo.items():
            run(name, cmd)
    (REPO / "docs" / "benchmarks.md").write_text(render())
    print(REPO / "docs" / "benchmarks.md")


if __name__ == "__main__":
    main()
