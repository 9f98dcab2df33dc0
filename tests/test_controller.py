"""The per-tick law against an independent matrix formulation, and its saturation."""

from __future__ import annotations

import random

import numpy as np
import pytest

from rip_daemon.control.observer_lqr import ObserverLqrController
from rip_daemon.run.session import design_from_config


def matrix_law(design, eta, y, r, limit):
    """u and the next eta, written with matrices straight from Eq. (29)-(33)."""
    x_hat = np.concatenate([y, eta + design.L_d @ y])
    u = float(np.clip(-(design.K @ (x_hat - np.array([r, 0, 0, 0]))).item(), -limit, limit))
    eta_next = design.Phi @ eta + design.Gamma_y @ y + design.Gamma_u.ravel() * u
    return u, eta_next, x_hat[2:]


def test_step_equals_matrix_formulation_including_saturation(paper_config):
    design = design_from_config(paper_config)
    ctrl = ObserverLqrController(design, 10.0)
    ctrl.reset(0.0, 0.0)
    eta = np.zeros(2)
    rng = random.Random(7)
    saturated = 0
    for k in range(2000):
        y = np.array([rng.uniform(-1, 1), rng.uniform(-0.3, 0.3)])
        r = 0.785 if k % 400 < 200 else -0.5
        u_ref, eta, xb = matrix_law(design, eta, y, r, 10.0)
        u = ctrl.step(float(y[0]), float(y[1]), r)
        ctrl.applied(u)
        assert u == pytest.approx(u_ref, abs=1e-9)
        assert (ctrl.alpha_dot_hat, ctrl.beta_dot_hat) == pytest.approx(tuple(xb), abs=1e-9)
        saturated += ctrl.saturated
    assert saturated > 0, "the input range should have exercised saturation"


def test_output_is_clamped_and_flagged(paper_config):
    ctrl = ObserverLqrController(design_from_config(paper_config), 5.0)
    ctrl.reset(0.0, 0.0)
    u = ctrl.step(0.0, 0.5, 0.0)  # a large pendulum angle asks for far more than 5 V
    assert abs(u) == 5.0 and ctrl.saturated


def test_disabled_outputs_zero_but_observer_converges_on_the_plant(paper_config):
    """On the sampled linear plant itself, the estimate error decays like Phi^k to nothing."""
    design = design_from_config(paper_config)
    ctrl = ObserverLqrController(design, 10.0)
    x = np.array([0.0, 0.02, 1.5, -2.0])  # moving, with the motor off
    ctrl.reset(x[0], x[1])
    for _ in range(60):  # 0.3 s: |z| = exp(-22 * 0.3), about 1e-3 of the initial error
        u = ctrl.step(float(x[0]), float(x[1]), 0.0, enabled=False)
        ctrl.applied(u)
        assert u == 0.0
        x_prev = x
        x = design.Ad @ x + design.Bd.ravel() * u
    # the estimate made at the last step refers to the state read then
    err = np.array([ctrl.alpha_dot_hat, ctrl.beta_dot_hat]) - x_prev[2:]
    assert np.max(np.abs(err)) < 0.01 * 2.0


def test_zoh_discretisation_lags_a_moving_plant_the_exact_one_does_not(paper_config):
    """Why `exact` is the default: holding y over the period biases the held-y observer."""
    from dataclasses import replace

    errors = {}
    for method in ("exact", "zoh"):
        cfg = replace(paper_config, controller=replace(
            paper_config.controller, observer=replace(paper_config.controller.observer, discretisation=method)))
        design = design_from_config(cfg)
        ctrl = ObserverLqrController(design, 10.0)
        x = np.array([0.0, 0.0, 1.0, 0.0])
        ctrl.reset(x[0], x[1])
        for _ in range(200):  # closed loop on the sampled linear plant, 1 s
            u = ctrl.step(float(x[0]), float(x[1]), 0.0)
            ctrl.applied(u)
            x_est = np.array([ctrl.alpha_dot_hat, ctrl.beta_dot_hat])
            x_read = x
            x = design.Ad @ x + design.Bd.ravel() * u
        errors[method] = np.max(np.abs(x_est - x_read[2:])) / max(1e-9, np.max(np.abs(x_read[2:])))
    assert errors["exact"] < 1e-6
    assert errors["zoh"] > 1e-3


def test_reset_starts_from_zero_velocity(paper_config):
    ctrl = ObserverLqrController(design_from_config(paper_config), 10.0)
    ctrl.reset(0.3, -0.1)
    ctrl.step(0.3, -0.1, 0.0, enabled=False)
    assert ctrl.alpha_dot_hat == pytest.approx(0.0, abs=1e-12)
    assert ctrl.beta_dot_hat == pytest.approx(0.0, abs=1e-12)


def test_the_observer_integrates_the_applied_voltage_not_the_commanded_one(paper_config):
    """A driver that clips (an AO range, a low supply) tells the observer what the motor got."""
    design = design_from_config(paper_config)
    told, untold = ObserverLqrController(design, 10.0), ObserverLqrController(design, 10.0)
    x = np.array([0.0, 0.05, 0.0, 0.0])
    for c in (told, untold):
        c.reset(x[0], x[1])
    for _ in range(100):  # the motor only ever gets half of what is asked, as a 5 V AO clip would do
        u = told.step(float(x[0]), float(x[1]), 0.0)
        untold.step(float(x[0]), float(x[1]), 0.0)
        applied = 0.5 * u
        told.applied(applied)
        untold.applied(u)
        x_read = x
        x = design.Ad @ x + design.Bd.ravel() * applied
    err_told = np.max(np.abs(np.array([told.alpha_dot_hat, told.beta_dot_hat]) - x_read[2:]))
    err_untold = np.max(np.abs(np.array([untold.alpha_dot_hat, untold.beta_dot_hat]) - x_read[2:]))
    assert err_told < 1e-6 < err_untold


def test_an_unknown_applied_voltage_falls_back_to_the_commanded_one(paper_config):
    design = design_from_config(paper_config)
    a, b = ObserverLqrController(design, 10.0), ObserverLqrController(design, 10.0)
    for c in (a, b):
        c.reset(0.0, 0.05)
    a.step(0.0, 0.05, 0.0)
    ub = b.step(0.0, 0.05, 0.0)
    a.applied(float("nan"))
    b.applied(ub)
    assert a.step(0.001, 0.05, 0.0) == b.step(0.001, 0.05, 0.0)
