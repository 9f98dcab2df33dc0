"""Example-based tests of every class of config error (issue 2 "Config errors", issue 5 "Faults
and bad input"): each bad config raises ConfigError (or DesignError for a design that would not
be stable) naming the key path, on one line, before any driver exists.

The cases at the bottom reproduce loader defects these tests found (since fixed); they stay as
regression tests.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from rip_daemon.config import MAX_CONFIG_BYTES, Config, config_from_data, load_config, parse_config
from rip_daemon.control.design import DesignError
from furuta.linear import linearise
from rip_daemon.schema import ConfigError
from rip_daemon.run.session import design_from_config

PAPER_SIM = Path(__file__).resolve().parents[1] / "config" / "paper-sim.yaml"
PAPER_K = [-3.8730, -49.9263, -2.0590, -3.630]

NAN, INF = float("nan"), float("inf")


# ----- helpers ----------------------------------------------------------------------------------
def base() -> dict:
    """A fresh copy of the valid paper-sim config, as yaml.safe_load returns it."""
    return yaml.safe_load(PAPER_SIM.read_text(encoding="utf-8"))


def _walk(doc: Any, path: tuple) -> Any:
    for key in path:
        doc = doc[key]
    return doc


def with_value(path: tuple, value: Any, doc: dict | None = None) -> dict:
    """The config with the value at `path` (a tuple of keys / list indexes) set or replaced."""
    doc = base() if doc is None else doc
    _walk(doc, path[:-1])[path[-1]] = value
    return doc


def without(path: tuple, doc: dict | None = None) -> dict:
    doc = base() if doc is None else doc
    del _walk(doc, path[:-1])[path[-1]]
    return doc


def with_k(k: Any, doc: dict | None = None) -> dict:
    """The config with K given verbatim instead of the LQR weights."""
    doc = without(("controller", "lqr"), doc)
    doc["controller"]["K"] = k
    return doc


def with_l(l_matrix: Any, doc: dict | None = None) -> dict:
    """The config with the observer L given verbatim instead of poles."""
    doc = without(("controller", "observer", "poles"), doc)
    doc["controller"]["observer"]["L"] = l_matrix
    return doc


def check_one_line(exc: ValueError, path: str) -> None:
    """The error names `path`, and its text is `<path>: <message>` on one line."""
    assert exc.path == path, str(exc)
    assert exc.message
    assert str(exc) == f"{path}: {exc.message}"
    assert len(str(exc).splitlines()) == 1, repr(str(exc))


def config_error(data: Any, path: str, fragment: str) -> ConfigError:
    with pytest.raises(ConfigError) as info:
        config_from_data(data)
    check_one_line(info.value, path)
    assert fragment in info.value.message, str(info.value)
    return info.value


def text_error(text: str, path: str, fragment: str) -> ConfigError:
    with pytest.raises(ConfigError) as info:
        parse_config(text)
    check_one_line(info.value, path)
    assert fragment in info.value.message, str(info.value)
    return info.value


def design_error(data: dict, path: str, fragment: str) -> DesignError:
    config = config_from_data(data)  # the loader accepts it: only the design can tell
    with pytest.raises(DesignError) as info:
        design_from_config(config)
    check_one_line(info.value, path)
    assert fragment in info.value.message, str(info.value)
    return info.value


def named_poles(message: str) -> list[complex]:
    """The poles a DesignError message lists, e.g. `poles [1.206+0j, ...] have |z| >= 1`."""
    match = re.search(r"poles \[([^\]]+)\]", message)
    assert match, message
    return [complex(p.strip()) for p in match.group(1).split(",")]


# ----- the valid config: the baseline every case below breaks in one place ---------------------
def test_paper_sim_config_loads_and_designs():
    config = load_config(PAPER_SIM)
    assert isinstance(config, Config)
    design = design_from_config(config)
    assert np.allclose(design.K.ravel(), PAPER_K, rtol=2e-4, atol=0)


def test_optional_sections_and_plant_keys_may_be_omitted():
    doc = base()
    for section in ("loop", "reference", "telemetry", "control"):
        del doc[section]
    del doc["plant"]["gravity"]  # every plant key has the paper's Table 1 default
    config = config_from_data(doc)
    assert config.plant.gravity == 9.8 and config.loop.rate_hz == 200.0


# ----- unknown keys at every level -------------------------------------------------------------
DISTURBANCE = {"kind": "sine", "amplitude": 1.5, "frequency": 10}
FAULT = {"at": 1.0, "kind": "nan"}


def _unknown_at(section: tuple) -> dict:
    doc = base()
    if section == ("driver", "sim", "disturbance"):
        doc["driver"]["sim"]["disturbance"] = dict(DISTURBANCE)
    if section == ("driver", "sim", "faults", 0):
        doc["driver"]["sim"]["faults"] = [dict(FAULT)]
    if section == ("driver", "roboclaw"):
        doc["driver"]["roboclaw"] = {"port": "/dev/ttyACM0"}
    if section == ("driver", "qnet"):
        doc["driver"]["qnet"] = {"amplifier_gain": 1.0}
    if section == ("loop", "realtime"):
        doc["loop"]["realtime"] = {}
    target = _walk(doc, section)
    target["bogus_key"] = 1
    return doc


@pytest.mark.parametrize("section, path", [
    ((), "bogus_key"),
    (("plant",), "plant.bogus_key"),
    (("loop",), "loop.bogus_key"),
    (("loop", "realtime"), "loop.realtime.bogus_key"),
    (("controller",), "controller.bogus_key"),
    (("controller", "lqr"), "controller.lqr.bogus_key"),
    (("controller", "observer"), "controller.observer.bogus_key"),
    (("limits",), "limits.bogus_key"),
    (("reference",), "reference.bogus_key"),
    (("reference", "steps", 2), "reference.steps[2].bogus_key"),
    (("driver",), "driver.bogus_key"),
    (("driver", "sim"), "driver.sim.bogus_key"),
    (("driver", "sim", "disturbance"), "driver.sim.disturbance.bogus_key"),
    (("driver", "sim", "faults", 0), "driver.sim.faults[0].bogus_key"),
    (("driver", "qnet"), "driver.qnet.bogus_key"),
    (("driver", "roboclaw"), "driver.roboclaw.bogus_key"),
    (("telemetry",), "telemetry.bogus_key"),
    (("control",), "control.bogus_key"),
], ids=lambda v: v if isinstance(v, str) else None)
def test_unknown_key_is_refused_with_its_path(section, path):
    exc = config_error(_unknown_at(section), path, "unknown")
    assert "known" in exc.message  # the message lists what is allowed there


def test_misspelt_key_lists_the_right_spelling():
    doc = base()
    doc["plant"]["arm_mas"] = doc["plant"].pop("arm_mass")
    exc = config_error(doc, "plant.arm_mas", "unknown key")
    assert "arm_mass" in exc.message


def test_non_text_key_is_unknown():
    config_error(with_value(("plant", 7), 1.0), "plant.7", "unknown key")


# ----- missing required keys -------------------------------------------------------------------
@pytest.mark.parametrize("section", ["plant", "controller", "limits", "driver"])
def test_missing_required_section(section):
    config_error(without((section,)), section, "missing")


@pytest.mark.parametrize("path", [
    ("limits", "voltage"), ("limits", "pendulum_angle"), ("limits", "arm_angle"), ("limits", "engage_angle"),
    ("controller", "lqr", "Q"), ("controller", "lqr", "R"), ("driver", "kind"),
], ids=".".join)
def test_missing_required_key(path):
    config_error(without(path), ".".join(path), "missing")


def test_missing_step_time():
    doc = without(("reference", "steps", 1, "at"))
    config_error(doc, "reference.steps[1].at", "missing")


def test_missing_disturbance_frequency():
    doc = with_value(("driver", "sim", "disturbance"), {"kind": "random", "amplitude": 1.0})
    config_error(doc, "driver.sim.disturbance.frequency", "missing")


def test_roboclaw_needs_a_port():
    doc = with_value(("driver",), {"kind": "roboclaw"})
    config_error(doc, "driver.roboclaw.port", "missing")


# ----- wrong types ------------------------------------------------------------------------------
@pytest.mark.parametrize("path, value, fragment", [
    # a string for a number (even one that looks like a number: YAML quoted it, so it is text)
    (("plant", "arm_mass"), "heavy", "expected a number, got the text 'heavy'"),
    (("plant", "arm_mass"), "0.095", "expected a number, got the text '0.095'"),
    (("controller", "lqr", "R"), "1", "expected a number"),
    (("limits", "voltage"), "10 V", "expected a number"),
    (("loop", "rate_hz"), None, "expected a number, got nothing"),
    # a bool for a number
    (("plant", "gravity"), True, "expected a number, got a boolean (True)"),
    (("limits", "voltage"), False, "expected a number, got a boolean (False)"),
    (("controller", "lqr", "R"), True, "expected a number, got a boolean"),
    (("controller", "lqr", "Q", 1), True, "expected a number, got a boolean"),
    (("driver", "sim", "initial_state", 0), False, "expected a number, got a boolean"),
    (("driver", "sim", "seed"), True, "expected a whole number, got a boolean"),
    # a list for a mapping
    (("plant",), [0.095, 0.024], "expected a mapping of keys, got a list of 2"),
    (("limits",), [10, 0.6, 3.5, 0.1], "expected a mapping of keys, got a list of 4"),
    (("controller", "lqr"), [15, 1, 0.1, 0.1], "expected a mapping of keys, got a list of 4"),
    (("driver", "sim"), [False], "expected a mapping of keys, got a list of 1"),
    (("loop",), [200], "expected a mapping of keys"),
    (("reference", "steps", 0), [0, 0.785], "expected a mapping of keys, got a list of 2"),
    # other mismatches
    (("driver", "sim", "substeps"), 4.5, "expected a whole number, got the number 4.5"),
    (("driver", "sim", "realtime"), 1, "expected true or false, got the number 1"),
    (("driver", "sim", "realtime"), "no", "expected true or false, got the text 'no'"),
    (("driver", "sim", "initial_state"), {"alpha": 0}, "expected a list, got a mapping"),
    (("reference", "steps"), {"at": 0, "amplitude": 1}, "expected a list, got a mapping"),
    (("telemetry", "path"), 42, "expected a non-empty text, got the number 42"),
    (("telemetry", "path"), "", "expected a non-empty text"),
    (("control", "socket"), ["/tmp/a.sock"], "expected a non-empty text, got a list of 1"),
    (("controller", "observer", "discretisation"), "foh", "expected one of exact, zoh; got the text 'foh'"),
], ids=lambda v: ".".join(map(str, v)) if isinstance(v, tuple) else None)
def test_wrong_type_is_refused_with_its_path(path, value, fragment):
    dotted = "".join(f"[{k}]" if isinstance(k, int) else (f".{k}" if i else k) for i, k in enumerate(path))
    config_error(with_value(path, value), dotted, fragment)


@pytest.mark.parametrize("value", [{"a": 1}, "15, 1, 0.1, 0.1", 15, None])
def test_q_that_is_not_a_list(value):
    config_error(with_value(("controller", "lqr", "Q"), value), "controller.lqr.Q",
                 "expected 4 numbers (the diagonal) or a 4x4 matrix")


def test_k_that_is_not_a_list():
    config_error(with_k("-3.87, -49.9, -2.06, -3.63"), "controller.K", "expected a list, got the text")


def test_driver_that_is_a_list():
    config_error(with_value(("driver",), ["sim"]), "driver", "expected a mapping")


@pytest.mark.parametrize("kind", ["serial", "SIM", 5, True, None, ["sim"]])
def test_unknown_driver_kind(kind):
    config_error(with_value(("driver", "kind"), kind), "driver.kind", "expected one of sim, qnet, roboclaw")


def test_sign_must_be_plus_or_minus_one():
    doc = with_value(("driver",), {"kind": "qnet", "qnet": {"amplifier_gain": 1.0, "arm_sign": 2}})
    config_error(doc, "driver.qnet.arm_sign", "expected one of 1, -1")


# ----- wrong lengths ----------------------------------------------------------------------------
def test_q_with_three_numbers_exact_message():
    with pytest.raises(ConfigError) as info:
        config_from_data(with_value(("controller", "lqr", "Q"), [15, 1, 0.1]))
    assert str(info.value) == "controller.lqr.Q: expected 4 numbers, got 3"
    assert info.value.path == "controller.lqr.Q"


def test_q_with_three_numbers_from_yaml_text():
    text = PAPER_SIM.read_text(encoding="utf-8").replace("Q: [15, 1, 0.1, 0.1]", "Q: [15, 1, 0.1]")
    assert text != PAPER_SIM.read_text(encoding="utf-8")
    with pytest.raises(ConfigError) as info:
        parse_config(text)
    assert str(info.value) == "controller.lqr.Q: expected 4 numbers, got 3"


@pytest.mark.parametrize("path, value, dotted, fragment", [
    (("controller", "lqr", "Q"), [15, 1, 0.1, 0.1, 0.1], "controller.lqr.Q", "expected 4 numbers, got 5"),
    (("controller", "lqr", "Q"), [], "controller.lqr.Q", "expected 4 numbers, got 0"),
    (("controller", "lqr", "Q"), [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "controller.lqr.Q", "a matrix Q must be 4x4"),
    (("controller", "lqr", "Q"), [[15, 0, 0, 0], [0, 1, 0, 0], [0, 0, 0.1], [0, 0, 0, 0.1]],
     "controller.lqr.Q", "a matrix Q must be 4x4"),
    (("controller", "observer", "poles"), [-22], "controller.observer.poles", "expected 2 numbers, got 1"),
    (("controller", "observer", "poles"), [-22, -24, -26], "controller.observer.poles", "expected 2 numbers, got 3"),
    (("driver", "sim", "initial_state"), [0, 0.1, 0], "driver.sim.initial_state", "expected 4 numbers, got 3"),
    (("driver", "sim", "initial_state"), [0] * 5, "driver.sim.initial_state", "expected 4 numbers, got 5"),
    (("reference", "steps"), [{"at": i, "amplitude": 0.0} for i in range(1001)], "reference.steps",
     "at most 1000 entries, got 1001"),
    (("loop", "realtime"), {"cpu_affinity": [0] * 5000}, "loop.realtime.cpu_affinity", "at most 1000 entries"),
], ids=lambda v: v if isinstance(v, str) and "." in v else None)
def test_wrong_length(path, value, dotted, fragment):
    config_error(with_value(path, value), dotted, fragment)


def test_k_with_three_numbers():
    config_error(with_k([-3.87, -49.9, -2.06]), "controller.K", "expected 4 numbers, got 3")


def test_l_with_a_short_row():
    config_error(with_l([[17.7, 1.8], [6.2]]), "controller.observer.L[1]", "expected 2 numbers, got 1")


def test_l_with_one_row():
    config_error(with_l([[17.7, 1.8]]), "controller.observer.L", "expected 2 entries, got 1")


# ----- non-positive masses and other bounds -----------------------------------------------------
@pytest.mark.parametrize("key", ["arm_mass", "pendulum_mass"])
@pytest.mark.parametrize("value, shown", [(0, "0"), (0.0, "0"), (-0.0, "-0"), (-0.024, "-0.024"), (-1, "-1")])
def test_non_positive_mass(key, value, shown):
    config_error(with_value(("plant", key), value), f"plant.{key}", f"must be positive, got {shown}")


@pytest.mark.parametrize("key", ["arm_length", "pendulum_length", "torque_constant", "back_emf_constant",
                                 "armature_resistance", "gravity"])
def test_other_non_positive_plant_parameters(key):
    config_error(with_value(("plant", key), 0), f"plant.{key}", "must be positive")


def test_negative_friction_but_zero_is_fine():
    config_error(with_value(("plant", "arm_friction"), -0.001), "plant.arm_friction", "must not be negative")
    config_from_data(with_value(("plant", "arm_friction"), 0))


@pytest.mark.parametrize("path, value, fragment", [
    (("limits", "voltage"), 0, "must be positive"),
    (("limits", "voltage"), 100, "must be at most 48"),
    (("limits", "pendulum_angle"), 4.0, "must be at most 3.14159"),
    (("loop", "rate_hz"), 0, "must be positive"),
    (("loop", "rate_hz"), 20000, "must be at most 10000"),
    (("driver", "sim", "substeps"), 0, "must be positive"),
    (("reference", "steps", 0, "at"), -1, "must not be negative"),
], ids=lambda v: ".".join(map(str, v)) if isinstance(v, tuple) else None)
def test_out_of_bounds(path, value, fragment):
    dotted = "".join(f"[{k}]" if isinstance(k, int) else (f".{k}" if i else k) for i, k in enumerate(path))
    config_error(with_value(path, value), dotted, fragment)


# ----- Q positive semi-definite, R positive -----------------------------------------------------
def test_q_diagonal_with_a_negative_entry():
    exc = config_error(with_value(("controller", "lqr", "Q"), [15, -1, 0.1, 0.1]), "controller.lqr.Q",
                       "must be positive semi-definite")
    assert "smallest eigenvalue -1" in exc.message


def test_q_symmetric_but_not_psd():
    q = [[1, 2, 0, 0], [2, 1, 0, 0], [0, 0, 0.1, 0], [0, 0, 0, 0.1]]  # eigenvalues 3, -1, 0.1, 0.1
    assert np.linalg.eigvalsh(np.array(q, dtype=float)).min() < 0 and all(v >= 0 for v in np.diag(q))
    exc = config_error(with_value(("controller", "lqr", "Q"), q), "controller.lqr.Q", "must be positive semi-definite")
    assert "smallest eigenvalue -1" in exc.message


def test_q_not_symmetric():
    q = [[15, 1, 0, 0], [0, 1, 0, 0], [0, 0, 0.1, 0], [0, 0, 0, 0.1]]
    config_error(with_value(("controller", "lqr", "Q"), q), "controller.lqr.Q", "must be symmetric")


def test_q_as_a_full_psd_matrix_equals_the_diagonal_form():
    q = [[15, 0, 0, 0], [0, 1, 0, 0], [0, 0, 0.1, 0], [0, 0, 0, 0.1]]
    design = design_from_config(config_from_data(with_value(("controller", "lqr", "Q"), q)))
    assert np.allclose(design.K.ravel(), PAPER_K, rtol=2e-4, atol=0)


def test_q_matrix_element_of_the_wrong_type():
    q = [[15, 0, 0, 0], [0, 1, 0, 0], [0, 0, "x", 0], [0, 0, 0, 0.1]]
    config_error(with_value(("controller", "lqr", "Q"), q), "controller.lqr.Q[2][2]", "expected a number")


@pytest.mark.parametrize("r", [0, 0.0, -0.0, -1, -1e-9])
def test_r_not_positive(r):
    config_error(with_value(("controller", "lqr", "R"), r), "controller.lqr.R", "must be positive")


# ----- exactly one of lqr / K, and of poles / L -------------------------------------------------
def test_both_lqr_and_k():
    doc = base()
    doc["controller"]["K"] = PAPER_K
    config_error(doc, "controller", "exactly one of controller.lqr")


@pytest.mark.parametrize("doc", [without(("controller", "lqr")), with_value(("controller", "lqr"), None)],
                         ids=["absent", "null"])
def test_neither_lqr_nor_k(doc):
    config_error(doc, "controller", "exactly one of controller.lqr")


def test_k_verbatim_loads():
    design = design_from_config(config_from_data(with_k(PAPER_K)))
    assert design.K_source == "given"


def test_both_poles_and_l():
    doc = base()
    doc["controller"]["observer"]["L"] = [[17.7, 1.8], [6.2, 16.4]]
    config_error(doc, "controller.observer", "exactly one of observer.poles and observer.L")


@pytest.mark.parametrize("doc", [without(("controller", "observer", "poles")), without(("controller", "observer"))],
                         ids=["empty observer", "no observer"])
def test_neither_poles_nor_l(doc):
    config_error(doc, "controller.observer", "exactly one of observer.poles and observer.L")


@pytest.mark.parametrize("poles, index, shown", [([-22, 3], 1, "3"), ([0, -24], 0, "0"), ([5, 6], 0, "5")])
def test_observer_poles_must_be_negative(poles, index, shown):
    config_error(with_value(("controller", "observer", "poles"), poles), f"controller.observer.poles[{index}]",
                 f"must be negative (a stable pole), got {shown}")


# ----- cross-field limits ----------------------------------------------------------------------
@pytest.mark.parametrize("engage", [0.6, 0.7, 3.0])
def test_engage_angle_not_below_pendulum_angle(engage):
    config_error(with_value(("limits", "engage_angle"), engage), "limits.engage_angle",
                 "must be smaller than limits.pendulum_angle")


@pytest.mark.parametrize("wait", [0.001, 0.05, 0.099])
def test_a_breakaway_probe_wait_is_off_or_at_least_a_tenth_of_a_second(wait):
    config_error(with_value(("limits", "stuck_arm_probe"), wait), "limits.stuck_arm_probe",
                 "0 (off) or at least 0.1 s")
    for fine in (0, 0.1, 0.3):
        config_from_data(with_value(("limits", "stuck_arm_probe"), fine))


# ----- NaN and infinities -----------------------------------------------------------------------
@pytest.mark.parametrize("path", [
    ("plant", "arm_mass"), ("plant", "gravity"), ("loop", "rate_hz"), ("controller", "lqr", "R"),
    ("controller", "lqr", "Q", 2), ("controller", "observer", "poles", 0), ("limits", "voltage"),
    ("limits", "engage_angle"), ("reference", "steps", 1, "amplitude"), ("driver", "sim", "initial_state", 1),
], ids=lambda p: ".".join(map(str, p)))
@pytest.mark.parametrize("value", [NAN, INF, -INF], ids=["nan", "inf", "-inf"])
def test_non_finite_number_is_refused(path, value):
    dotted = "".join(f"[{k}]" if isinstance(k, int) else (f".{k}" if i else k) for i, k in enumerate(path))
    config_error(with_value(path, value), dotted, f"expected a finite number, got {value}")


def test_non_finite_k_and_q_matrix_entries():
    config_error(with_k([-3.87, NAN, -2.06, -3.63]), "controller.K[1]", "expected a finite number, got nan")
    q = [[15, 0, 0, 0], [0, 1, 0, 0], [0, 0, 0.1, INF], [0, 0, INF, 0.1]]
    config_error(with_value(("controller", "lqr", "Q"), q), "controller.lqr.Q[2][3]", "expected a finite number, got inf")


@pytest.mark.parametrize("spelling, shown", [(".nan", "nan"), (".NaN", "nan"), (".inf", "inf"), ("-.Inf", "-inf"),
                                             ("+.INF", "inf"), ("1.0e+400", "inf"), ("-1.0e+400", "-inf")])
def test_yaml_spellings_of_non_finite_numbers(spelling, shown):
    text = PAPER_SIM.read_text(encoding="utf-8").replace("voltage: 10 ", f"voltage: {spelling} ")
    text_error(text, "limits.voltage", f"expected a finite number, got {shown}")


@pytest.mark.parametrize("spelling", ["1e400", "1.0e400"])
def test_exponent_without_a_dot_or_sign_beyond_the_float_range_is_not_finite(spelling):
    # PyYAML's YAML 1.1 resolver reads these as text; the config loader reads them as YAML 1.2 and
    # JSON do, as numbers (test_config_yaml_numbers.py), so they are infinite like `1.0e+400`
    text = PAPER_SIM.read_text(encoding="utf-8").replace("voltage: 10 ", f"voltage: {spelling} ")
    text_error(text, "limits.voltage", "expected a finite number, got inf")


def test_exponent_without_a_dot_and_sign_is_a_number():
    text = PAPER_SIM.read_text(encoding="utf-8").replace("voltage: 10 ", "voltage: 1e1 ")
    assert parse_config(text).limits.voltage == 10.0


# ----- designs that would not be stable: DesignError naming the offending poles -----------------
def _assert_unstable_poles_named(exc: DesignError) -> None:
    assert "unstable" in exc.message and "|z| >= 1" in exc.message
    poles = named_poles(exc.message)
    assert poles and all(abs(p) >= 1.0 - 1e-3 for p in poles), exc.message


def test_k_with_the_wrong_sign():
    exc = design_error(with_k([-v for v in PAPER_K]), "controller", "sampled closed loop")
    _assert_unstable_poles_named(exc)


def test_k_stable_in_continuous_time_but_not_when_sampled_at_200_hz():
    k = [20 * v for v in PAPER_K]
    a, b = linearise(config_from_data(base()).plant)
    assert np.linalg.eigvals(a - b @ np.array([k])).real.max() < 0  # fine as a continuous law
    exc = design_error(with_k(k), "controller", "sampled closed loop")
    _assert_unstable_poles_named(exc)


def test_lqr_design_too_slow_a_loop_rate():
    exc = design_error(with_value(("loop", "rate_hz"), 5), "controller", "sampled closed loop")
    _assert_unstable_poles_named(exc)


def test_given_l_with_an_unstable_observer():
    exc = design_error(with_l([[-50.0, 0.0], [0.0, -50.0]]), "controller.observer", "not all in the left half-plane")
    assert any(p.real >= 0 for p in named_poles(exc.message)), exc.message


# ----- the file itself: encoding, YAML, size, shape ----------------------------------------------
def test_non_utf8_bytes(tmp_path):
    raw = PAPER_SIM.read_bytes()
    offset = raw.index(b"# M1")
    bad = tmp_path / "latin1.yaml"
    bad.write_bytes(raw[:offset] + b"\xb5" + raw[offset:])  # a Latin-1 micro sign in a comment
    with pytest.raises(ConfigError) as info:
        load_config(bad)
    check_one_line(info.value, str(bad))
    assert info.value.message == f"not UTF-8 text (byte {offset})"


@pytest.mark.parametrize("blob", [b"\xff\xfe", b"\xc3\x28", b"\xed\xa0\x80", b"\xc0\xaf", b"\xf8\x88\x80\x80\x80"],
                         ids=["ff-fe", "bad-continuation", "surrogate", "overlong", "5-byte"])
def test_invalid_utf8_sequences(tmp_path, blob):
    bad = tmp_path / "bad.yaml"
    bad.write_bytes(b"plant:\n  arm_mass: " + blob + b"\n")
    with pytest.raises(ConfigError) as info:
        load_config(bad)
    check_one_line(info.value, str(bad))
    assert "not UTF-8 text" in info.value.message


def test_utf16_file_is_not_utf8(tmp_path):
    bad = tmp_path / "utf16.yaml"
    bad.write_bytes(PAPER_SIM.read_text(encoding="utf-8").encode("utf-16"))
    with pytest.raises(ConfigError) as info:
        load_config(bad)
    assert info.value.message == "not UTF-8 text (byte 0)"


@pytest.mark.parametrize("snippet", [
    "plant: !!python/object:furuta.FurutaParameters {arm_mass: 1.0}",
    "plant: !!python/object/new:dict {}",
    "plant: !!python/name:os.system",
    "plant: !!python/module:os",
    "plant: !!python/tuple [1, 2]",
    "plant: !!python/str arm",
    "plant: !custom {arm_mass: 1.0}",
    "plant: !<tag:example.com,2000:plant> {arm_mass: 1.0}",
], ids=lambda s: s.split()[1])
def test_yaml_tags_that_safe_load_refuses(snippet):
    exc = text_error(snippet + "\n", "yaml", "could not determine a constructor for the tag")
    assert "line 1, column 8" in exc.message


def test_python_object_apply_tag_is_refused_and_never_executed(tmp_path):
    marker = tmp_path / "pwned"
    path = tmp_path / "evil.yaml"
    path.write_text(f"!!python/object/apply:os.system ['touch {marker}']\n", encoding="utf-8")
    with pytest.raises(ConfigError) as info:
        load_config(path)
    check_one_line(info.value, "yaml")
    assert "python/object/apply:os.system" in info.value.message
    assert not marker.exists()


def test_refused_tag_deep_in_the_paper_config():
    text = PAPER_SIM.read_text(encoding="utf-8").replace("Q: [15, 1, 0.1, 0.1]", "Q: !!python/tuple [15, 1, 0.1, 0.1]")
    line = 1 + text.splitlines().index("    Q: !!python/tuple [15, 1, 0.1, 0.1]      # diagonal of Q")
    exc = text_error(text, "yaml", "could not determine a constructor")
    assert f"at line {line}," in exc.message


@pytest.mark.parametrize("text, where", [
    ("plant: {arm_mass: 0.095\n", "line 2"),
    ("plant:\n\tarm_mass: 0.095\n", "line 2, column 1"),
    ("plant:\n  arm_mass: 0.095\n bad_indent: 1\n", "line 3"),
    ("plant: 'unterminated\n", "line 2"),
    ("plant: arm_mass: 0.095\n", "line 1"),
    ("plant: *nowhere\n", "line 1"),
    ("plant: [1, 2\n", "line 2"),
    ("---\nplant: {}\n---\nplant: {}\n", "line 3"),
], ids=["unclosed-flow", "tab", "indent", "quote", "nested-colon", "undefined-alias", "unclosed-list", "two-docs"])
def test_yaml_syntax_error_names_the_line(text, where):
    text_error(text, "yaml", where)


def test_yaml_syntax_error_in_the_paper_config_from_a_file(tmp_path):
    lines = PAPER_SIM.read_text(encoding="utf-8").splitlines(keepends=True)
    index = next(i for i, ln in enumerate(lines) if ln.strip().startswith("R: 1"))
    lines[index] = "    R: [1\n"
    path = tmp_path / "broken.yaml"
    path.write_text("".join(lines), encoding="utf-8")
    with pytest.raises(ConfigError) as info:
        load_config(path)
    check_one_line(info.value, "yaml")
    assert "line" in info.value.message


@pytest.mark.parametrize("text", ["", "\n\n", "# only a comment\n", "---\n", "~\n", "null\n"],
                         ids=["empty", "blank", "comment", "doc-marker", "tilde", "null"])
def test_empty_document(tmp_path, text):
    path = tmp_path / "empty.yaml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ConfigError) as info:
        load_config(path)
    check_one_line(info.value, "config")
    assert "top level must be a mapping" in info.value.message


@pytest.mark.parametrize("text", ["- plant\n- controller\n", "[1, 2, 3]\n", "42\n", "just words\n", "true\n"],
                         ids=["block-list", "flow-list", "number", "string", "bool"])
def test_top_level_not_a_mapping(text):
    text_error(text, "config", "top level must be a mapping")


def test_huge_file_is_refused_before_parsing(tmp_path):
    path = tmp_path / "huge.yaml"
    text = PAPER_SIM.read_text(encoding="utf-8")
    padding = MAX_CONFIG_BYTES + 1 - len(text.encode("utf-8"))
    path.write_text(text + "#" * (padding - 1) + "\n", encoding="utf-8")
    assert path.stat().st_size == MAX_CONFIG_BYTES + 1
    with pytest.raises(ConfigError) as info:
        load_config(path)
    check_one_line(info.value, str(path))
    assert info.value.message == f"config file is larger than {MAX_CONFIG_BYTES} bytes"


def test_huge_file_of_garbage_is_refused_by_size_first(tmp_path):
    path = tmp_path / "garbage.yaml"
    path.write_bytes(b"\xff" * (2 * MAX_CONFIG_BYTES))
    with pytest.raises(ConfigError) as info:
        load_config(path)
    assert "larger than" in info.value.message


def test_file_of_exactly_the_size_limit_loads(tmp_path):
    path = tmp_path / "limit.yaml"
    text = PAPER_SIM.read_text(encoding="utf-8")
    padding = MAX_CONFIG_BYTES - len(text.encode("utf-8"))
    path.write_text(text + "#" * (padding - 1) + "\n", encoding="utf-8")
    assert path.stat().st_size == MAX_CONFIG_BYTES
    assert isinstance(load_config(path), Config)


def test_utf8_bom_is_accepted(tmp_path):
    path = tmp_path / "bom.yaml"
    path.write_bytes(b"\xef\xbb\xbf" + PAPER_SIM.read_bytes())
    assert isinstance(load_config(path), Config)


def test_missing_file(tmp_path):
    path = tmp_path / "nope.yaml"
    with pytest.raises(ConfigError) as info:
        load_config(path)
    check_one_line(info.value, str(path))
    assert "cannot read the config file" in info.value.message and "No such file" in info.value.message


def test_directory_instead_of_a_file(tmp_path):
    with pytest.raises(ConfigError) as info:
        load_config(tmp_path)
    check_one_line(info.value, str(tmp_path))
    assert "cannot read the config file" in info.value.message


def test_absurd_nesting_is_a_config_error():
    text_error("plant: " + "[" * 50000 + "]" * 50000 + "\n", "yaml", "cannot be read")


def test_integer_too_long_for_python_is_a_config_error():
    # Python refuses int() of more than 4300 decimal digits (ValueError); the loader maps it
    text_error("plant: {arm_mass: " + "9" * 5000 + "}\n", "yaml", "cannot be read")


# ----- loader defects found by these tests, fixed; kept as regression tests --------------------
# Each reason is the defect in one line; the fuzz file (test_config_fuzz.py) has the same classes
# as properties.
BUG_BIG_INT = ("loader bug: schema.number()/convert() call float() on YAML ints beyond the float range: "
               "OverflowError, not ConfigError")
BUG_KEY_TEXT = ("loader bug: unknown keys go into the error path raw (str(key)): a key with a line break "
                "gives a multi-line error, an empty top-level key an empty path")
BUG_CORE_TAGS = ("loader bug: parse_config lets IndexError/KeyError/AttributeError from yaml.safe_load "
                 "through for core tags with bad content (!!int \"\", !!bool abc, !!timestamp abc)")
BUG_DESIGN_EXTREMES = ("design bug: extreme finite numbers pass the loader and crash design_from_config with "
                       "ZeroDivisionError / numpy LinAlgError instead of DesignError")
BIG_INT = "1" + "0" * 400  # a valid YAML int, beyond the float range


@pytest.mark.parametrize("path", [("plant", "arm_mass"), ("controller", "lqr", "R"), ("driver", "sim", "seed"),
                                  ("controller", "lqr", "Q", 0)], ids=lambda p: ".".join(map(str, p)))
def test_integer_beyond_float_range_is_a_config_error(path):
    with pytest.raises(ConfigError):
        config_from_data(with_value(path, int(BIG_INT)))


def test_integer_beyond_float_range_in_the_yaml_file(tmp_path):
    path = tmp_path / "bigint.yaml"
    path.write_text(PAPER_SIM.read_text(encoding="utf-8").replace("arm_mass: 0.095", f"arm_mass: {BIG_INT}"),
                    encoding="utf-8")
    with pytest.raises(ConfigError) as info:
        load_config(path)
    assert info.value.path == "plant.arm_mass"


@pytest.mark.parametrize("where", [(), ("plant",), ("driver", "sim")], ids=["top", "plant", "driver.sim"])
def test_unknown_key_with_a_line_break_gives_one_line(where):
    doc = base()
    _walk(doc, where)["arm\nmass"] = 1
    with pytest.raises(ConfigError) as info:
        config_from_data(doc)
    assert len(str(info.value).splitlines()) == 1, repr(str(info.value))


def test_empty_top_level_key_is_named():
    with pytest.raises(ConfigError) as info:
        parse_config(PAPER_SIM.read_text(encoding="utf-8") + '"": 1\n')
    assert info.value.path.strip() not in ("", ":"), str(info.value)


@pytest.mark.parametrize("value", ['!!int ""', '!!int "+"', '!!int _', '!!float ""', '!!bool ""', "!!bool abc",
                                   "!!timestamp abc", '!!timestamp "2020-01-01 "'])
def test_core_tag_with_bad_content_is_a_config_error(value):
    with pytest.raises(ConfigError) as info:
        parse_config(f"plant: {{arm_mass: {value}}}\n")
    assert info.value.path == "yaml"


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
@pytest.mark.parametrize("doc", [
    with_value(("plant", "arm_length"), 1e-300),                     # ZeroDivisionError in model.linearise
    with_value(("plant", "gravity"), 1e308),                         # LinAlgError: SVD did not converge
    with_value(("loop", "rate_hz"), 1e-300),                         # LinAlgError: infs or NaNs
    with_k([1e308] * 4),                                             # LinAlgError: infs or NaNs
], ids=["arm_length-1e-300", "gravity-1e308", "rate_hz-1e-300", "K-1e308"])
def test_extreme_finite_numbers_give_config_or_design_errors(doc):
    with pytest.raises((ConfigError, DesignError)):
        design_from_config(config_from_data(doc))


# ----- duplicate keys (PyYAML keeps the last one silently; the loader refuses them) -------------------
def _with_line_after(anchor: str, line: str) -> tuple[str, int]:
    """The paper config with `line` inserted after the first line starting with `anchor`;
    returns the text and the new line's number."""
    lines = PAPER_SIM.read_text(encoding="utf-8").splitlines(keepends=True)
    at = next(i for i, ln in enumerate(lines) if ln.startswith(anchor)) + 1
    lines.insert(at, line)
    return "".join(lines), at + 1


@pytest.mark.parametrize("anchor,line,path", [
    ("limits:", "limits:\n", "limits"),
    ("  voltage:", "  voltage: 24\n", "limits.voltage"),
    ("    Q:", "    Q: [1, 1, 1, 1]\n", "controller.lqr.Q"),
    ("    substeps:", "    substeps: 8\n", "driver.sim.substeps"),
], ids=["section", "limits.voltage", "controller.lqr.Q", "driver.sim.substeps"])
def test_duplicate_key_names_its_path_and_line(anchor, line, path):
    text, number = _with_line_after(anchor, line)
    with pytest.raises(ConfigError) as info:
        parse_config(text)
    check_one_line(info.value, path)
    assert info.value.message == f"duplicate key (line {number})"


@pytest.mark.parametrize("text,path", [
    ("plant: {arm_mass: 1, arm_mass: 2}\n", "plant.arm_mass"),
    ('control: {socket: /a, "socket": /b}\n', "control.socket"),
    ("reference:\n  steps:\n    - {at: 1, amplitude: 0.1}\n    - {at: 2, at: 3, amplitude: 0.1}\n",
     "reference.steps[1].at"),
    ("driver:\n  sim:\n    disturbance: {kind: sine, kind: random}\n", "driver.sim.disturbance.kind"),
    ("plant: {1: a, 1: b}\n", "plant.1"),
], ids=["flow", "quoted-spelling", "in-a-list", "deep", "number-key"])
def test_duplicate_key_at_any_depth(text, path):
    with pytest.raises(ConfigError) as info:
        parse_config(text)
    check_one_line(info.value, path)
    assert info.value.message.startswith("duplicate key (line ")


def test_a_merge_key_overridden_is_not_a_duplicate():
    base_text = PAPER_SIM.read_text(encoding="utf-8")
    text = base_text.replace("limits:\n", "limits:\n  <<: {voltage: 3}\n", 1)
    assert parse_config(text).limits.voltage == 10   # the explicit key wins, as YAML says


def test_an_alias_cycle_is_still_a_plain_error():
    with pytest.raises(ConfigError):
        parse_config("plant: &a [*a]\n")


# ----- telemetry.keep ------------------------------------------------------------------------------
def test_telemetry_keep_is_optional_and_a_whole_number():
    assert config_from_data(base()).telemetry.keep is None
    doc = with_value(("telemetry", "keep"), 5)
    assert config_from_data(doc).telemetry.keep == 5
    assert config_from_data(with_value(("telemetry", "keep"), 0)).telemetry.keep == 0


@pytest.mark.parametrize("value,fragment", [(-1, "must not be negative"), (2.5, "expected a whole number"),
                                            ("all", "expected a whole number"), (True, "expected a whole number")])
def test_telemetry_keep_bad_values(value, fragment):
    config_error(with_value(("telemetry", "keep"), value), "telemetry.keep", fragment)
