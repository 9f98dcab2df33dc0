"""Physically correct nonlinear Furuta-pendulum dynamics, its linear counterpart, and RK4.

Arm: a uniform rod of mass M1, length L1, turning about its end. Pendulum: a uniform rod of
mass M2, length L2, pivoted at the arm tip, beta = 0 upright. Lagrangian (paper Eq. 4-7 with
its typos corrected, as in Cazzolato and Prime 2011; docs/model.md derives it):

  T = (M1 L1^2/6 + M2 L1^2/2 + M2 L2^2 sin^2(b)/6) a'^2 + M2 L1 L2 cos(b) a' b'/2 + M2 L2^2 b'^2/6
  V = M2 g L2 cos(b) / 2,   Q = [tau - Br a', -Bp b'],   tau = Kt (V - Km a') / Rm.

Written with plain floats: a 4-state model is far cheaper in Python than small numpy arrays.
"""

from __future__ import annotations

import math

from furuta.parameters import FurutaParameters


class FurutaDynamics:
    """x' = f(x, V) of the nonlinear plant, x = (alpha, beta, alpha_dot, beta_dot)."""

    def __init__(self, p: FurutaParameters) -> None:
        m1, m2, l1, l2 = p.arm_mass, p.pendulum_mass, p.arm_length, p.pendulum_length
        self._j_arm = m1 * l1 * l1 / 3.0 + m2 * l1 * l1      # arm inertia with the pendulum upright
        self._j_swing = m2 * l2 * l2 / 3.0                   # pendulum about its pivot; also the sin^2 coefficient
        self._coupling = m2 * l1 * l2 / 2.0
        self._gravity_torque = m2 * p.gravity * l2 / 2.0
        self._kt_over_r = p.torque_constant / p.armature_resistance
        self._km = p.back_emf_constant
        self._br = p.arm_friction
        self._bp = p.pendulum_damping

    def mass_matrix(self, beta: float) -> tuple[float, float, float]:
        """(J11, J12, J22) of the joints' mass matrix at pendulum angle beta (kg m^2)."""
        sb = math.sin(beta)
        return (self._j_arm + self._j_swing * sb * sb, self._coupling * math.cos(beta), self._j_swing)

    def derivative(self, x: tuple[float, float, float, float], volts: float,
                   pendulum_held: bool = False, pendulum_torque: float = 0.0) -> tuple[float, float, float, float]:
        """State derivative at x under `volts`. A held pendulum (a hand on it) has beta'' = 0;
        `pendulum_torque` (N m) is an outside torque on the pendulum's joint, a push."""
        _, b, ad, bd = x
        sb, cb = math.sin(b), math.cos(b)
        j_swing = self._j_swing
        j11 = self._j_arm + j_swing * sb * sb
        j12 = self._coupling * cb
        tau = self._kt_over_r * (volts - self._km * ad)
        f1 = tau - self._br * ad - 2.0 * j_swing * sb * cb * ad * bd + self._coupling * sb * bd * bd
        if pendulum_held:
            return (ad, 0.0, f1 / j11, 0.0)
        f2 = -self._bp * bd + j_swing * sb * cb * ad * ad + self._gravity_torque * sb + pendulum_torque
        det = j11 * j_swing - j12 * j12
        return (ad, bd, (j_swing * f1 - j12 * f2) / det, (j11 * f2 - j12 * f1) / det)

    def voltage_for(self, x: tuple[float, float, float, float], alpha_ddot: float) -> float:
        """The motor voltage that gives the arm acceleration `alpha_ddot` (rad/s^2) at state x:
        the arm row solved for the torque with the pendulum row eliminated (model inversion)."""
        _, b, ad, bd = x
        sb, cb = math.sin(b), math.cos(b)
        j_swing = self._j_swing
        j11 = self._j_arm + j_swing * sb * sb
        j12 = self._coupling * cb
        f2 = -self._bp * bd + j_swing * sb * cb * ad * ad + self._gravity_torque * sb
        tau = ((j11 - j12 * j12 / j_swing) * alpha_ddot + self._br * ad + 2.0 * j_swing * sb * cb * ad * bd
               - self._coupling * sb * bd * bd + j12 / j_swing * f2)
        return tau / self._kt_over_r + self._km * ad

    def pendulum_energy(self, beta: float, beta_dot: float) -> float:
        """The pendulum's energy about its pivot as a multiple of m g l (l: pivot to centre of
        mass), 0 upright at rest and -2 hanging at rest: the quantity swing-up pumps."""
        return 0.5 * self._j_swing * beta_dot * beta_dot / self._gravity_torque + math.cos(beta) - 1.0


class LinearDynamics:
    """x' = A x + B V: the linearised plant, for comparison with the paper's simulations."""

    def __init__(self, a: object, b: object) -> None:
        self._a = [[float(v) for v in row] for row in a]
        self._b = [float(row[0]) if hasattr(row, "__len__") else float(row) for row in b]

    def derivative(self, x: tuple[float, float, float, float], volts: float,
                   pendulum_held: bool = False) -> tuple[float, float, float, float]:
        a, b = self._a, self._b
        out = [sum(a[i][j] * x[j] for j in range(4)) + b[i] * volts for i in range(4)]
        if pendulum_held:
            out[1] = 0.0
            out[3] = 0.0
        return (out[0], out[1], out[2], out[3])


def rk4_step(f, x: tuple[float, float, float, float], v_start: float, v_mid: float, v_end: float,
             h: float, pendulum_held: bool = False) -> tuple[float, float, float, float]:
    """One classical Runge-Kutta step of size h; the input is sampled at the stage times."""
    x0, x1, x2, x3 = x
    k1 = f(x, v_start, pendulum_held)
    hh = 0.5 * h
    k2 = f((x0 + hh * k1[0], x1 + hh * k1[1], x2 + hh * k1[2], x3 + hh * k1[3]), v_mid, pendulum_held)
    k3 = f((x0 + hh * k2[0], x1 + hh * k2[1], x2 + hh * k2[2], x3 + hh * k2[3]), v_mid, pendulum_held)
    k4 = f((x0 + h * k3[0], x1 + h * k3[1], x2 + h * k3[2], x3 + h * k3[3]), v_end, pendulum_held)
    s = h / 6.0
    return (x0 + s * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]),
            x1 + s * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1]),
            x2 + s * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2]),
            x3 + s * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3]))
