"""Smoke test of docs/tools: the alternative velocity estimators through the real loop, and the disturbance input."""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pytest

TOOLS = Path(__file__).resolve().parent.parent / "docs" / "tools"
sys.path.insert(0, str(TOOLS))

import experiments as ex  # noqa: E402
from estimators import BackwardDifferenceLqrController, FilteredDifferenceLqrController  # noqa: E402
from hal.sim.config import DisturbanceConfig  # noqa: E402
from rip_daemon.config import Config, load_config  # noqa: E402
from rip_daemon.control.observer_lqr import ObserverLqrController  # noqa: E402
from rip_daemon.reports.plot import read_telemetry  # noqa: E402
from rip_daemon.run.simulate import run_simulation  # noqa: E402

NOISE = 0.001  # rad, about a third of an encoder count
ESTIMATORS: dict[str, Callable[..., Any]] = {
    "observer": ObserverLqrController,
    "backward_difference": BackwardDifferenceLqrController,
    "filtered_matched": lambda d, v: FilteredDifferenceLqrController(d, v, 50.0, "matched"),
    "filtered_tustin": lambda d, v: FilteredDifferenceLqrController(d, v, 50.0, "tustin"),
}


@pytest.fixture(scope="module")
def base() -> Config:
    """paper-sim.yaml as shipped."""
    return load_config(ex.BASE_CONFIG)


@pytest.fixture(scope="module")
def estimator_runs(base: Config, tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict[str, Any]]:
    """Each estimator driving the LQR through the loop: a pi/4 step at 0.5 s, 2.5 s, same noise seed."""
    cfg = ex.with_steps(ex.with_sim(base, noise_std=NOISE, seed=7), [(0.5, math.pi / 4)])
    out = {}
    for name, factory in ESTIMATORS.items():
        path = tmp_path_factory.mktemp(name) / "run.csv"
        res = ex.run_with_controller(cfg, factory, duration=2.5, initial_state=(0.0, 0.0, 0.0, 0.0),
                                     telemetry_path=str(path))
        data = read_telemetry(path)
        t = np.asarray(data["t"])
        keep = (t >= 0.3) & (np.asarray(data["state"]) == "balancing")
        cols = {k: np.asarray(v, dtype=float)[keep] for k, v in data.items() if k not in ("state", "fault")}
        out[name] = {"result": res, "stats": ex.telemetry_stats(path, 0.3), "cols": cols}
    return out


def test_runner_is_run_simulation(base: Config) -> None:
    """With the project's controller the swap-in runner gives run_simulation's numbers exactly."""
    cfg = ex.with_sim(base, noise_std=NOISE, seed=3)
    a = run_simulation(cfg, duration=3.0, initial_state=(0.0, 0.02, 0.0, 0.0))
    b = ex.run_with_controller(cfg, ObserverLqrController, duration=3.0, initial_state=(0.0, 0.02, 0.0, 0.0))
    for key in ("ticks", "fell", "fault", "max_abs_beta", "max_abs_u", "saturated_fraction", "integrals", "steps"):
        assert a[key] == b[key], key


@pytest.mark.parametrize("name", list(ESTIMATORS))
def test_estimates_follow_true_velocities(estimator_runs: dict[str, dict[str, Any]], name: str) -> None:
    """Every estimator balances through the step and its estimates move with the simulator's true velocities."""
    run = estimator_runs[name]
    assert not run["result"]["fell"] and run["result"]["fault"] is None
    c = run["cols"]
    assert len(c["t"]) > 400
    for est, true in (("alpha_dot_hat", "alpha_dot_true"), ("beta_dot_hat", "beta_dot_true")):
        corr = float(np.corrcoef(c[est], c[true])[0, 1])
        assert corr > 0.6, (est, corr)  # measured: backward difference 0.87 / 0.67, observer 0.999 / 0.995
    assert run["stats"]["rms_alpha_dot_true"] > 0.3  # the step really moves the arm


def test_observer_error_below_differentiation(estimator_runs: dict[str, dict[str, Any]]) -> None:
    """Under noise the observer's velocity errors are far below the differences'; the 50 Hz filter helps a little."""
    obs = estimator_runs["observer"]["stats"]
    bd = estimator_runs["backward_difference"]["stats"]
    lp = estimator_runs["filtered_matched"]["stats"]
    for key in ("rms_alpha_dot_err", "rms_beta_dot_err"):
        assert obs[key] * 4.0 < bd[key], key        # measured about 16x
        assert lp[key] < 0.85 * bd[key], key        # measured about 0.69x
        assert obs[key] < 0.2 * obs[key.replace("_err", "_true")], key  # measured 0.03x and 0.10x
    assert obs["rms_u"] * 2.0 < bd["rms_u"]         # the difference noise goes straight into u


def _balance(base: Config, disturbance: DisturbanceConfig | None, tmp: Path, beta0: float = 0.02,
             **sim: Any) -> dict[str, float]:
    """3 s of balancing from beta = beta0 under a disturbance; RMS figures of the true state."""
    cfg = ex.with_steps(ex.with_sim(base, disturbance=disturbance, **sim), ())
    path = tmp / "run.csv"
    res = run_simulation(cfg, duration=3.0, initial_state=(0.0, beta0, 0.0, 0.0), telemetry_path=str(path))
    assert not res["fell"] and res["fault"] is None
    return ex.telemetry_stats(path, 0.0)


def test_low_frequency_sine_disturbance_moves_the_arm(base: Config, tmp_path: Path) -> None:
    """1.5 sin(2 pi t) V at the plant input swings the arm by far more than the undisturbed loop moves."""
    quiet = _balance(base, None, tmp_path)
    shaken = _balance(base, DisturbanceConfig(kind="sine", amplitude=1.5, frequency=1.0), tmp_path)
    assert shaken["rms_alpha_true"] > 5.0 * quiet["rms_alpha_true"]  # measured 0.42 vs 0.022 rad
    assert shaken["rms_alpha_true"] > 0.2


def test_high_frequency_sine_disturbance_is_filtered_by_the_plant(base: Config, tmp_path: Path) -> None:
    """From rest (20 substeps, ideal encoders), a 200 Hz sine moves the arm less than 1/100 as much as a 1 Hz one."""
    fine = {"substeps": 20, "encoder_counts_per_rev": 1 << 22}
    low = _balance(base, DisturbanceConfig(kind="sine", amplitude=1.5, frequency=1.0), tmp_path, 0.0, **fine)
    high = _balance(base, DisturbanceConfig(kind="sine", amplitude=1.5, frequency=200.0), tmp_path, 0.0, **fine)
    assert 0.0 < high["rms_alpha_true"] < 0.01 * low["rms_alpha_true"]  # measured 6e-4 vs 0.42 rad
