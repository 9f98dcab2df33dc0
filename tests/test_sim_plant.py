"""The simulated plant: physics checks that do not rely on the code under test's own numbers."""

from __future__ import annotations

import math

import pytest

from hal import DriverContext, DriverIOError
from hal.sim.config import DisturbanceConfig, SimConfig
from hal.sim.disturbance import Disturbance
from hal.sim.driver import SimDriver
from furuta import FurutaDynamics, FurutaParameters, rk4_step
from rip_daemon.run.clock import VirtualClock

FRICTIONLESS = FurutaParameters(arm_friction=0.0, pendulum_damping=0.0)


def energy(p: FurutaParameters, x) -> float:
    """Kinetic + potential energy from the Lagrangian written out independently (docs/model.md)."""
    _, b, ad, bd = x
    m1, m2, l1, l2 = p.arm_mass, p.pendulum_mass, p.arm_length, p.pendulum_length
    t = (m1 * l1**2 / 6 + m2 * l1**2 / 2 + m2 * l2**2 * math.sin(b) ** 2 / 6) * ad**2 \
        + m2 * l1 * l2 * math.cos(b) * ad * bd / 2 + m2 * l2**2 * bd**2 / 6
    return t + m2 * p.gravity * l2 * math.cos(b) / 2


def integrate(f, x, seconds, h=1e-4, volts=0.0):
    for _ in range(int(round(seconds / h))):
        x = rk4_step(f, x, volts, volts, volts, h)
    return x


def test_energy_is_conserved_without_friction_or_motor_current():
    # With Kt = 0 there is no motor torque and no back-EMF braking: a conservative system.
    p = FurutaParameters(arm_friction=0.0, pendulum_damping=0.0, torque_constant=1e-12)
    f = FurutaDynamics(p).derivative
    x0 = (0.0, 2.5, 3.0, -1.0)
    x1 = integrate(f, x0, 2.0)
    assert energy(p, x1) == pytest.approx(energy(p, x0), rel=1e-7)


def test_hanging_down_is_stable_and_upright_is_not():
    f = FurutaDynamics(FurutaParameters()).derivative
    down = integrate(f, (0.0, math.pi - 0.2, 0.0, 0.0), 20.0, h=1e-3)
    assert abs(math.remainder(down[1] - math.pi, 2 * math.pi)) < 0.05  # damped towards hanging
    up = integrate(f, (0.0, 0.01, 0.0, 0.0), 1.0, h=1e-3)
    assert abs(up[1]) > 0.5  # fell


def test_angular_momentum_about_vertical_axis_is_conserved_without_torque():
    p = FurutaParameters(arm_friction=0.0, pendulum_damping=0.0, torque_constant=1e-12)
    f = FurutaDynamics(p).derivative
    m1, m2, l1, l2 = p.arm_mass, p.pendulum_mass, p.arm_length, p.pendulum_length

    def momentum(x):  # dL/d(alpha_dot): alpha is cyclic
        _, b, ad, bd = x
        j = m1 * l1**2 / 3 + m2 * l1**2 + m2 * l2**2 * math.sin(b) ** 2 / 3
        return j * ad + m2 * l1 * l2 * math.cos(b) * bd / 2

    x0 = (0.0, 1.0, 2.0, 4.0)
    assert momentum(integrate(f, x0, 1.0)) == pytest.approx(momentum(x0), rel=1e-7)


def make_driver(clock: VirtualClock, **kw) -> SimDriver:
    ctx = DriverContext(clock=clock.now, voltage_limit=10.0, period_s=0.005)
    d = SimDriver(SimConfig(plant=FurutaParameters(), **kw), ctx)
    d.open()
    return d


def test_readings_are_quantised_to_encoder_counts():
    clock = VirtualClock()
    d = make_driver(clock, initial_state=(0.123456, 0.0100, 0.0, 0.0), encoder_counts_per_rev=2048)
    alpha, beta = d.read()
    q = 2 * math.pi / 2048
    assert alpha / q == pytest.approx(round(alpha / q), abs=1e-9)
    assert abs(alpha - 0.123456) <= q / 2
    assert abs(beta - 0.0100) <= q / 2


def test_plant_advances_with_the_clock_and_holds_the_voltage():
    clock = VirtualClock()
    d = make_driver(clock, initial_state=(0.0, math.pi, 0.0, 0.0), encoder_counts_per_rev=1 << 20)
    d.write(5.0)
    clock.sleep_until(0.2)
    d.read()
    assert d.plant_time == pytest.approx(0.2, abs=1e-9)
    assert d.ground_truth()[2] > 1.0  # the arm spun up under the held 5 V


def test_held_pendulum_does_not_fall_until_released():
    clock = VirtualClock()
    d = make_driver(clock, initial_state=(0.0, 0.05, 0.0, 0.0), held_until=1.0)
    clock.sleep_until(0.9)
    d.read()
    assert d.ground_truth()[1] == pytest.approx(0.05)
    clock.sleep_until(1.8)
    d.read()
    assert abs(d.ground_truth()[1]) > 0.5


def test_noise_is_seeded_and_reproducible():
    readings = []
    for _ in range(2):
        clock = VirtualClock()
        d = make_driver(clock, initial_state=(0.0, math.pi, 0.0, 0.0), noise_std=0.01, seed=3)
        readings.append([d.read() for _ in range(5)])
    assert readings[0] == readings[1]
    assert len({r[0] for r in readings[0]}) > 1


def test_random_disturbance_is_bounded_and_held_for_one_period():
    d = Disturbance(DisturbanceConfig(kind="random", amplitude=0.5, frequency=10.0), seed=1)
    values = [d(k * 0.01) for k in range(100)]
    assert all(abs(v) <= 0.5 for v in values)
    assert values[0] == values[9] and values[10] != values[9]


def test_sine_disturbance_value():
    d = Disturbance(DisturbanceConfig(kind="sine", amplitude=1.5, frequency=2.0), seed=0)
    assert d(0.125) == pytest.approx(1.5)


def test_base_refuses_non_finite_voltage_and_clamps():
    clock = VirtualClock()
    d = make_driver(clock)
    assert d.write(25.0) == 10.0
    with pytest.raises(DriverIOError):
        d.write(float("nan"))
    d.close()
    d.close()  # idempotent
    assert d.safe_off() is False


def test_the_sim_path_imports_no_device_library_and_no_daemon_code():
    import subprocess
    import sys

    code = ("import sys, hal, hal.sim.driver, hal.sim.config; "
            "bad = [m for m in sys.modules if m.split('.')[0] in ('serial', 'nidaqmx', 'grpc', 'rip_daemon')]; "
            "print(bad); sys.exit(1 if bad else 0)")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
