"""Physics of the plant: equilibria, free fall, gyroscopic term, momentum, motors, ground."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from flightcore.frames import euler_to_dcm
from flightcore.params import load_vehicle
from sitl.dynamics import (
    NO_EXO,
    f,
    hover_rotors,
    hover_state,
    make_derivative,
    rest_state,
    rotor_wrench,
)
from sitl.integrators import rk4_step
from sitl.motors import motor_step
from sitl.plant import ExitStatus, Plant

P = load_vehicle()
ZERO4 = (0.0, 0.0, 0.0, 0.0)


def test_hover_is_an_equilibrium() -> None:
    dx = f(hover_state(P, pos_ned_m=(1.0, 2.0, -3.0)), hover_rotors(P), params=P)
    assert max(abs(v) for v in dx) < 1e-12


def test_free_fall_at_g_with_rotors_stopped() -> None:
    params = replace(P, linear_drag_n_s_m=0.0)               # the paper's drag-free model
    x = rest_state(pos_ned_m=(0.0, 0.0, -100.0))
    dx = f(x, ZERO4, params=params)
    assert dx[5] == pytest.approx(P.gravity_m_s2)          # down is +z in NED
    plant = Plant(params, x, ZERO4)
    for _ in range(1000):                                    # 1 s
        plant.step(ZERO4, NO_EXO, 1e-3)
    assert plant.x[5] == pytest.approx(P.gravity_m_s2, rel=1e-9)
    assert plant.x[4] == pytest.approx(-100.0 + 0.5 * P.gravity_m_s2, rel=1e-9)


def test_rotor_wrench_matches_eq4_signs() -> None:
    """Eq. (4): U2 = l b (W4^2 - W2^2) rolls right-down, U3 = l b (W3^2 - W1^2) pitches up."""
    h = P.hover_omega_rad_s
    _, roll, pitch, yaw = rotor_wrench((h, h, h, h * 1.1), P)
    assert roll > 0 and pitch == 0 and yaw > 0
    x = hover_state(P)
    dx = f(x, (h, h, h, h * 1.1), params=P)
    assert dx[7] > 0                                          # p' > 0: right side goes down
    dx = f(x, (h, h, h * 1.1, h), params=P)
    assert dx[9] > 0                                          # q' > 0: nose goes up


def test_gyroscopic_term_is_minus_omega_cross_h() -> None:
    """Rotor momentum h = -I_r Omega z_FRD (rotors 1/3 spin +z, 2/4 -z, from eq. 4's yaw
    sign); the gyroscopic torque -w x h does no work, unlike the paper's printed signs."""
    params = replace(P, drag_coeff_nm_s2=0.0, rotor_inertia_kg_m2=1e-3)
    w = 500.0
    u = (0.0, w, 0.0, w)                                      # Omega = W2 + W4 = 2w
    x = list(rest_state(pos_ned_m=(0.0, 0.0, -10.0)))
    p, q = 0.3, -0.2
    x[7], x[9] = p, q
    dx_spin = f(x, u, params=params)
    dx_none = f(x, u, params=replace(params, rotor_inertia_kg_m2=0.0))
    big_omega = 2 * w
    hz = -params.rotor_inertia_kg_m2 * big_omega
    # -(w x h) for h = (0, 0, hz): (-q hz, p hz, 0)
    assert (dx_spin[7] - dx_none[7]) * params.ixx_kg_m2 == pytest.approx(-q * hz)
    assert (dx_spin[9] - dx_none[9]) * params.iyy_kg_m2 == pytest.approx(p * hz)
    power = (p * (dx_spin[7] - dx_none[7]) * params.ixx_kg_m2
             + q * (dx_spin[9] - dx_none[9]) * params.iyy_kg_m2)
    assert power == pytest.approx(0.0, abs=1e-12)


def test_torque_free_spin_conserves_angular_momentum() -> None:
    """No torque (d = 0, balanced rotors): R (I w + h) is constant in NED over 2 s of RK4."""
    # gravity does not rotate it; the yaw damping is a torque (tested on its own below)
    params = replace(P, drag_coeff_nm_s2=0.0, yaw_damping_nm_s_rad=0.0)
    w = 300.0
    u = (0.0, w, 0.0, w)
    x = list(rest_state(pos_ned_m=(0.0, 0.0, -10.0)))
    x[6], x[8] = 0.2, -0.3
    x[7], x[9], x[11] = 1.5, -2.0, 3.0

    def momentum(s: tuple[float, ...]) -> np.ndarray:
        R = np.array(euler_to_dcm(s[6], s[8], s[10])).reshape(3, 3)
        body = np.array([params.ixx_kg_m2 * s[7], params.iyy_kg_m2 * s[9],
                         params.izz_kg_m2 * s[11] - params.rotor_inertia_kg_m2 * 2 * w])
        return R @ body

    L0 = momentum(x)
    state = tuple(x)
    for _ in range(2000):
        state = rk4_step(make_derivative(params), state, u, u, u, ZERO4, NO_EXO, 1e-3)
    assert np.allclose(momentum(state), L0, rtol=1e-7, atol=1e-10)


def test_motor_lag_and_limits() -> None:
    up = motor_step(ZERO4, (500.0,) * 4, P.motor_tau_up_s, P)
    assert up[0] == pytest.approx(500.0 * (1 - math.exp(-1)))
    down = motor_step((500.0,) * 4, ZERO4, P.motor_tau_down_s, P)
    assert down[0] == pytest.approx(500.0 * math.exp(-1))
    sat = motor_step(ZERO4, (1e6,) * 4, 10.0, P)
    assert sat[0] == pytest.approx(P.omega_max_rad_s)


def test_ground_contact_rest_and_liftoff() -> None:
    plant = Plant(P, rest_state(), ZERO4)
    for _ in range(500):
        assert plant.step(ZERO4, NO_EXO, 1e-3) is ExitStatus.OK
    assert plant.landed and plant.x[4] == 0.0 and plant.x[5] == 0.0
    climb = (P.hover_omega_rad_s * 1.2,) * 4
    for _ in range(1000):
        plant.step(climb, NO_EXO, 1e-3)
    assert not plant.landed and plant.x[4] < -0.1


def test_hard_landing_is_a_ground_crash() -> None:
    plant = Plant(P, rest_state(pos_ned_m=(0.0, 0.0, -20.0)), ZERO4)
    status = ExitStatus.OK
    for _ in range(5000):
        status = plant.step(ZERO4, NO_EXO, 1e-3)
        if status is not ExitStatus.OK:
            break
    assert status is ExitStatus.GROUND_CRASH


def test_nan_input_ends_with_nan_status() -> None:
    plant = Plant(P, hover_state(P, pos_ned_m=(0.0, 0.0, -5.0)), hover_rotors(P))
    assert plant.step((math.nan,) * 4, NO_EXO, 1e-3) is ExitStatus.NAN


def test_external_force_and_wind_drag() -> None:
    x = hover_state(P, pos_ned_m=(0.0, 0.0, -5.0))
    w = (10.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0)
    assert f(x, hover_rotors(P), w, params=P)[1] == pytest.approx(10.0 / P.mass_kg)
    wind = (0.0,) * 6 + (3.0, 0.0, 0.0) + (1.0,) * 4
    assert f(x, hover_rotors(P), wind, params=P)[1] == pytest.approx(
        P.linear_drag_n_s_m * 3.0 / P.mass_kg)


def test_failed_rotor_produces_nothing() -> None:
    h = P.hover_omega_rad_s
    eff = (0.0,) * 9 + (0.0, 1.0, 1.0, 1.0)
    u1, tx, ty, _ = rotor_wrench((h, h, h, h), P, eff[9:])
    assert u1 == pytest.approx(3 * P.thrust_coeff_n_s2 * h * h)
    dx = f(hover_state(P), (h, h, h, h), eff, params=P)
    assert dx[9] > 0 and dx[5] > 0                            # pitches up (rear lost), sinks
    assert tx == 0 and ty > 0
