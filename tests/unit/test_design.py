"""Control design: linearisation vs Jacobian, LQR vs CARE, stability, mixer, attitude stage."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.linalg import solve_continuous_are

from flightcore.cascade import Cascade, Rates
from flightcore.config import load_controller
from flightcore.design import design
from flightcore.errors import ConfigError
from flightcore.linearize import axis_model, hover_model, integral_axis_model
from flightcore.mixer import mix
from flightcore.params import load_vehicle
from sitl.dynamics import f, hover_rotors, hover_state, rotor_wrench

P = load_vehicle()


def _jacobian(fun, x0: np.ndarray, eps: float = 1e-6) -> np.ndarray:
    cols = []
    for i in range(x0.size):
        d = np.zeros_like(x0)
        d[i] = eps
        cols.append((np.array(fun(x0 + d)) - np.array(fun(x0 - d))) / (2 * eps))
    return np.array(cols).T


def test_linearisation_matches_numerical_jacobian() -> None:
    x0 = np.array(hover_state(P))
    wh = np.array(hover_rotors(P))
    A_num = _jacobian(lambda x: f(tuple(x), tuple(wh), params=P), x0)
    # Inputs (dU1, tau_x, tau_y, tau_z) through the inverse of eq. (4)'s Jacobian at hover.
    dU_dw = _jacobian(lambda w: rotor_wrench(tuple(w), P), wh)
    B_num = _jacobian(lambda w: f(tuple(x0), tuple(w), params=P), wh) @ np.linalg.inv(dU_dw)
    A, B = hover_model(P)
    assert np.allclose(A, A_num, atol=1e-6)
    assert np.allclose(B, B_num, atol=1e-5)
    # The sign corrections of DESIGN.md: x'' = -g theta, y'' = +g phi, z'' = -dU1/m.
    assert A[1, 8] == pytest.approx(-P.gravity_m_s2)
    assert A[3, 6] == pytest.approx(P.gravity_m_s2)
    assert B[5, 0] == pytest.approx(-1 / P.mass_kg)


@pytest.mark.parametrize("name", ["paper", "default"])
def test_lqr_gains_equal_scipy_care_and_stabilise(name: str) -> None:
    cfg = load_controller(name)
    gains = design(cfg, P)
    g = P.gravity_m_s2
    if name == "paper":
        models = [(axis_model(-g), cfg.lqr_q_x, cfg.lqr_r_xy, gains.k_x),
                  (axis_model(g), cfg.lqr_q_y, cfg.lqr_r_xy, gains.k_y),
                  (axis_model(1.0), cfg.lqr_q_z, cfg.lqr_r_z, gains.k_z)]
    else:
        m3 = integral_axis_model()
        models = [(m3, cfg.lqr_q_x, cfg.lqr_r_xy, gains.k_x),
                  (m3, cfg.lqr_q_y, cfg.lqr_r_xy, gains.k_y),
                  (m3, cfg.lqr_q_z, cfg.lqr_r_z, gains.k_z)]
    for (A, B), q, r, k in models:
        R = np.array([[r]])
        X = solve_continuous_are(A, B, np.diag(q), R)
        K = np.linalg.solve(R, B.T @ X)
        assert np.allclose(K.ravel(), k, rtol=1e-6)
        assert np.max(np.linalg.eigvals(A - B @ K).real) < 0


def test_invalid_weights_are_refused() -> None:
    cfg = load_controller("default")
    with pytest.raises(ConfigError):
        design(cfg.with_values(lqr_r_z=0.0), P)
    with pytest.raises(ConfigError):
        load_controller("default").with_values(lqr_q_x=(1.0, math.nan, 1.0))
    with pytest.raises(ConfigError):
        load_controller("default").with_values(lqr_q_x=(1.0, 1.0))


def test_paper_gains_read_as_torques_are_unstable_when_sampled() -> None:
    """k_d = 8 N m s/rad on I_x = 0.0044 kg m^2 at 500 Hz: k_d T / I = 3.6 > 2."""
    cfg = load_controller("paper").with_values(pd_in_torque_units=True)
    with pytest.raises(ConfigError, match="unstable sampled attitude loop"):
        design(cfg, P)


def test_cascade_redesign_keeps_old_gains_on_failure() -> None:
    c = Cascade(load_controller("default"), P)
    old = c.gains
    with pytest.raises(ConfigError):
        c.redesign(c.config.with_values(lqr_r_xy=0.0))
    assert c.gains is old
    c.redesign(c.config.with_values(lqr_q_x=(500.0, 500.0, 50.0)))
    assert c.gains.k_x != old.k_x


def test_rates_must_divide() -> None:
    with pytest.raises(ConfigError):
        Rates(1000, 300, 500)
    assert Rates(1000, 100, 500).attitude_every == 2


@pytest.mark.parametrize("thrust,torque", [(4.905, (0.01, -0.02, 0.003)),
                                           (8.0, (-0.05, 0.04, -0.01))])
def test_mixer_inverts_eq4(thrust: float, torque: tuple[float, float, float]) -> None:
    w, sat = mix(thrust, torque, P)
    assert not sat
    assert rotor_wrench(w, P) == pytest.approx((thrust, *torque), rel=1e-9, abs=1e-12)


def test_mixer_gives_up_yaw_first_then_collective() -> None:
    w, sat = mix(10.0, (0.0, 0.0, 0.2), P)                 # impossible yaw
    u1, tx, _, tz = rotor_wrench(w, P)
    assert sat and u1 == pytest.approx(10.0) and tx == pytest.approx(0.0, abs=1e-12)
    assert 0 < tz < 0.2
    w, sat = mix(20.0, (0.5, 0.0, 0.05), P)                # impossible roll at this thrust
    u1, tx, _, tz = rotor_wrench(w, P)
    assert sat and tx == pytest.approx(0.5) and tz == pytest.approx(0.0, abs=1e-9)
    assert u1 < 20.0
    assert all(P.omega_min_rad_s <= wi <= P.omega_max_rad_s for wi in w)


@pytest.mark.parametrize("torque", [(0.0, 2.0, 0.0), (1.5, -1.5, 0.1), (-0.4, 0.9, -0.05)])
@pytest.mark.parametrize("thrust", [2.0, 4.905, 15.0])
def test_mixer_never_raises_the_collective(thrust: float, torque: tuple[float, float, float]
                                           ) -> None:
    """PX4 with air mode off (MC_AIRMODE 0): a roll/pitch demand the rotors cannot give at
    this thrust lowers the collective or scales roll and pitch down together, in the demanded
    direction; it never raises the thrust (with air mode a saturated tilt is a climb)."""
    w, sat = mix(thrust, torque, P)
    u1, tx, ty, _ = rotor_wrench(w, P)
    assert sat
    assert u1 <= thrust * (1 + 1e-9)
    assert tx * torque[1] == pytest.approx(ty * torque[0], abs=1e-9)       # same direction
    assert 0.0 <= tx / torque[0] <= 1.0 + 1e-9 if torque[0] else tx == pytest.approx(0.0)
    assert all(P.omega_min_rad_s - 1e-9 <= wi <= P.omega_max_rad_s + 1e-9 for wi in w)
