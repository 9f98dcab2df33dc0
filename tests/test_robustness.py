"""`robustness`: the sampled rigs, the same results whatever runs them (this process, a process
pool, a Dask LocalCluster), the nominal margins checked against the simulated plant, the CLI."""

from __future__ import annotations

import dataclasses
import json

import pytest

from hal.sim.config import AmplifierConfig, FrictionConfig
from rip_daemon.robustness.margins import margins
from rip_daemon.robustness.sampling import VARIED, SweepSpec, draw, sample_config
from rip_daemon.robustness.sweep import run_samples
from rip_daemon.run.session import design_from_config, with_sim_driver
from rip_daemon.run.simulate import run_simulation
from tests.conftest import with_sim


def test_draws_stay_within_the_spread_and_the_configured_rig(paper_config):
    cfg = with_sim(paper_config, friction=FrictionConfig(arm_coulomb=0.003), amplifier=AmplifierConfig(deadband=0.65))
    spec = SweepSpec(config=cfg, spread=0.2, duration=1.0, seed=5)
    draws = [draw(spec, i) for i in range(200)]
    assert set(draws[0]["deviation"]) == set(VARIED) and "gravity" not in VARIED
    assert all(abs(d) <= 0.2 for dr in draws for d in dr["deviation"].values())
    assert all(0.0 <= dr["arm_coulomb"] <= 0.003 and 0.0 <= dr["deadband"] <= 0.65 for dr in draws)
    assert max(dr["deadband"] for dr in draws) > 0.5  # the range is used, not just its bottom
    assert draw(spec, 17) == draws[17]                # a sample depends on (seed, index) only
    truth = sample_config(spec, draws[3]).driver.settings
    assert truth.plant.arm_mass == pytest.approx(cfg.plant.arm_mass * (1 + draws[3]["deviation"]["arm_mass"]))
    assert truth.friction.arm_coulomb == draws[3]["arm_coulomb"] and truth.amplifier.deadband == draws[3]["deadband"]
    assert sample_config(spec, draws[3]).plant == cfg.plant  # the controller is still designed from plant:


def test_the_same_seed_gives_the_same_results_whatever_runs_them(paper_config):
    import distributed  # the `sweep` extra, part of the `test` extra
    spec = SweepSpec(config=paper_config, spread=0.3, duration=2.0, seed=11)
    here = run_samples(spec, 6, workers=1)
    pool = run_samples(spec, 6, workers=2)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        dask = run_samples(spec, 6, dask_address=cluster.scheduler_address)
    assert [s["index"] for s in here] == list(range(6))
    assert json.dumps(here, sort_keys=True) == json.dumps(pool, sort_keys=True) == json.dumps(dask, sort_keys=True)


def hold_still(config, **sim):
    """The nominal design on the linearised plant from 0.02 rad, with `sim` changes: did it hold?"""
    config = dataclasses.replace(config, reference=dataclasses.replace(config.reference, steps=()))
    config = with_sim_driver(config, initial_state=(0.0, 0.02, 0.0, 0.0), dynamics="linear")
    settings = dataclasses.replace(config.driver.settings, **sim)
    config = dataclasses.replace(config, driver=dataclasses.replace(config.driver, sections={"sim": settings}))
    return not run_simulation(config, duration=20.0)["fell"]


def test_the_margins_agree_with_the_simulated_plant(paper_config):
    """Measurement delay (whole periods) and a gain on the motor voltage, on the sim itself: the
    loop must hold just inside each margin and fail just outside it."""
    m = margins(design_from_config(paper_config))
    periods = m["delay_margin_periods"]
    assert 6.0 < periods < 7.0  # so 6 periods of delay must hold and 7 must not
    assert hold_still(paper_config, delay_ticks=6) and not hold_still(paper_config, delay_ticks=7)
    low = m["gain_margin_lower"]
    assert hold_still(paper_config, amplifier=AmplifierConfig(gain=low * 1.05))
    assert not hold_still(paper_config, amplifier=AmplifierConfig(gain=low * 0.95))
    assert m["gain_margin_upper"] > 10 and 20 < m["phase_margin_deg"] < 45


def test_the_cli_prints_the_contract_fields_and_a_map(tmp_path):
    from tests.test_cli_bad_input import run_cli
    from tests.conftest import PAPER_SIM

    out = tmp_path / "map.png"
    proc = run_cli("robustness", "--config", str(PAPER_SIM), "--samples", "12", "--duration", "3", "--spread", "0.6",
                   "--workers", "2", "--json", "-o", str(out), cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)
    for key in ("samples", "balanced_fraction", "worst", "margins", "wall_s", "workers"):
        assert key in summary
    assert summary["samples"] == 12 and summary["workers"] == 2
    assert 0.0 <= summary["balanced_fraction"] < 1.0  # +/-60 % breaks some rigs
    assert summary["worst"]["balanced"] is False and summary["worst"]["fault"]
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "12/12 samples" in proc.stderr  # progress


@pytest.mark.parametrize("args, fragment", [
    (["--samples", "0"], "--samples"), (["--spread", "1.5"], "--spread"), (["--spread", "0"], "--spread"),
    (["--duration", "-1"], "--duration"),
    (["--samples", "2", "--duration", "1", "--dask", "nonsense"], "--dask nonsense"),
])
def test_bad_options_are_refused_in_one_line(tmp_path, args, fragment):
    from tests.test_cli_bad_input import run_cli
    from tests.conftest import PAPER_SIM

    proc = run_cli("robustness", "--config", str(PAPER_SIM), *args, cwd=tmp_path)
    assert proc.returncode == 2 and proc.stdout == "" and fragment in proc.stderr and "Traceback" not in proc.stderr
