"""Three-rotor flight: the plant terms that matter when spinning, the relaxed hover of this
airframe, the three-rotor mixer and the IMU-based rotor-failure detector."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from flightcore.estimator.measurements import ImuSample
from flightcore.faultdetect import DetectorConfig, DetectorMemory, detect_step
from flightcore.frames import dcm_to_euler
from flightcore.params import load_vehicle
from flightcore.rotorloss import ThreeRotorMixer, relaxed_hover, rotor_positions_frd
from sitl.dynamics import NO_EXO, f, make_derivative, rest_state, rotor_wrench
from sitl.integrators import rk4_step
from sitl.scenario import load_scenario

# The Hummingbird with the rotor-loss scenarios' yaw damping (their [plant] table).
P = load_scenario("rotor-loss-hover").vehicle(load_vehicle())
ZERO4 = (0.0, 0.0, 0.0, 0.0)


def _exo(failed: int = 0) -> tuple[float, ...]:
    return (0.0,) * 9 + tuple(0.0 if i == failed - 1 else 1.0 for i in range(4))


# ---- plant terms ---------------------------------------------------------------------------
def test_yaw_damping_torque_is_minus_gamma_r() -> None:
    x = list(rest_state(pos_ned_m=(0.0, 0.0, -5.0)))
    x[11] = 17.0
    dx = f(tuple(x), ZERO4, params=P)
    assert P.yaw_damping_nm_s_rad == pytest.approx(2.75e-3)
    assert load_vehicle().yaw_damping_nm_s_rad == 0.0      # normal flights: the paper's model
    assert dx[11] * P.izz_kg_m2 == pytest.approx(-P.yaw_damping_nm_s_rad * 17.0)
    assert f(tuple(x), ZERO4, params=replace(P, yaw_damping_nm_s_rad=0.0))[11] == 0.0


def test_spin_settles_where_rotor_drag_balances_the_damping() -> None:
    """Rotors 2/4 only (no tilt torque): r -> d (s2 + s4) / gamma with time constant I_z/gamma."""
    w = 480.0
    u = (0.0, w, 0.0, w)
    deriv = make_derivative(P)
    x = rest_state(pos_ned_m=(0.0, 0.0, -1e3))
    for _ in range(8000):                       # 8 s = 2.5 time constants
        x = rk4_step(deriv, x, u, u, u, ZERO4, NO_EXO, 1e-3)
    r_eq = P.drag_coeff_nm_s2 * 2 * w * w / P.yaw_damping_nm_s_rad
    tau = P.izz_kg_m2 / P.yaw_damping_nm_s_rad
    assert x[11] == pytest.approx(r_eq * (1.0 - math.exp(-8.0 / tau)), rel=1e-4)


def test_rotor_acceleration_reaction_torque_and_a_lost_propeller() -> None:
    """Speeding rotor 2 up gives +I_r dOmega_2 on z (eq. 4 sign); a lost propeller gives none."""
    h = P.hover_omega_rad_s
    u = (h, h, h, h)
    du = (0.0, 1000.0, 0.0, 0.0)
    x = rest_state(pos_ned_m=(0.0, 0.0, -5.0))
    d_ok = make_derivative(P)(x, u, NO_EXO, du)
    d_lost = make_derivative(P)(x, u, _exo(2), du)
    assert d_ok[11] * P.izz_kg_m2 == pytest.approx(P.rotor_inertia_kg_m2 * 1000.0)
    # Rotor 2 lost: its drag torque and reaction are gone, rotor 4's drag remains.
    assert d_lost[11] * P.izz_kg_m2 == pytest.approx(P.drag_coeff_nm_s2 * h * h * (-1 - 1 + 1))


def test_gyroscopic_coupling_at_high_yaw_rate() -> None:
    """At r = 17 rad/s a tilt rate precesses: p' = q (r (I_y - I_z) + I_r Omega) / I_x, where a
    lost rotor's propeller no longer contributes to Omega."""
    h = 480.0
    u = (h, h, h, h)
    x = list(rest_state(pos_ned_m=(0.0, 0.0, -5.0)))
    x[9], x[11] = 1.0, 17.0
    dx = f(tuple(x), u, _exo(1), params=replace(P, yaw_damping_nm_s_rad=0.0))
    big_omega = h + h - h                        # rotor 1's momentum is gone
    expect = (17.0 * (P.iyy_kg_m2 - P.izz_kg_m2) + P.rotor_inertia_kg_m2 * big_omega) \
        / P.ixx_kg_m2
    assert dx[7] == pytest.approx(expect)
    assert abs(dx[7]) > 10.0                     # 12 rad/s^2 per rad/s of q: no small term


def test_motor_limits_bound_three_rotor_thrust() -> None:
    mixer = ThreeRotorMixer(P, 1)
    u, sat = mixer.mix(30.0, 0.0, 0.0)           # beyond what three rotors can give
    assert sat and max(u) == pytest.approx(P.omega_max_rad_s) and u[0] == 0.0


# ---- relaxed hover -------------------------------------------------------------------------
@pytest.mark.parametrize("failed", [1, 2, 3, 4])
def test_relaxed_hover_is_an_equilibrium_of_the_plant(failed: int) -> None:
    """The closed form puts the plant at constant body rates with no vertical acceleration."""
    eq = relaxed_hover(P, failed, 0.5)
    n = np.array(eq.axis_frd)
    z = np.array([0.0, 0.0, 1.0])
    v, c = np.cross(n, z), float(n @ z)
    V = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    R = np.eye(3) + V + V @ V / (1.0 + c)          # rotates n onto world down
    roll, pitch, yaw = dcm_to_euler(tuple(R.flatten()))
    p, q, r = eq.rate_frd_rad_s
    x = (0.0, 0.0, 0.0, 0.0, -5.0, 0.0, roll, p, pitch, q, yaw, r)
    u = tuple(math.sqrt(fi / P.thrust_coeff_n_s2) for fi in eq.thrust_n)
    dx = f(x, u, _exo(failed), params=P)
    for i in (7, 9, 11):
        assert dx[i] == pytest.approx(0.0, abs=1e-9)
    assert dx[5] == pytest.approx(0.0, abs=1e-9)
    assert max(u) < 0.8 * P.omega_max_rad_s       # inside the motor limits, with margin


def test_relaxed_hover_numbers_for_this_airframe() -> None:
    """Rotor 1 lost, rho = 0.5: neighbours 2.00 N, front rotor 1.00 N, r = 17.45 rad/s
    (2.8 rev/s), p = -3.45 rad/s (11.2 deg between thrust and spin axis)."""
    eq = relaxed_hover(P, 1, 0.5)
    fn = eq.thrust_n[1]
    kappa = P.drag_coeff_nm_s2 / P.thrust_coeff_n_s2
    p, q, r = eq.rate_frd_rad_s
    assert eq.thrust_n[0] == 0.0 and eq.thrust_n[3] == fn
    assert eq.thrust_n[2] == pytest.approx(0.5 * fn)
    assert r == pytest.approx(kappa * 1.5 * fn / P.yaw_damping_nm_s_rad)   # yaw balance
    assert 2.5 * fn * r / eq.spin_rad_s == pytest.approx(P.mass_kg * P.gravity_m_s2)
    assert q == pytest.approx(0.0, abs=1e-12)
    assert (fn, r, p) == pytest.approx((2.00, 17.45, -3.45), abs=0.01)
    # Rotors 2/4 lost spin the other way.
    assert relaxed_hover(P, 2, 0.5).rate_frd_rad_s[2] == pytest.approx(-r)


def test_relaxed_hover_needs_yaw_damping() -> None:
    with pytest.raises(ValueError, match="yaw damping"):
        relaxed_hover(replace(P, yaw_damping_nm_s_rad=0.0), 1)


@pytest.mark.parametrize("failed", [1, 2, 3, 4])
def test_three_rotor_mixer_delivers_thrust_and_tilt_torques(failed: int) -> None:
    """The torque the opposite rotor at 1 N gives plus a little across it: exactly delivered."""
    mixer = ThreeRotorMixer(P, failed)
    ox, oy = rotor_positions_frd(P)[(failed + 1) % 4]
    want = (5.0, -oy * 1.0 + 0.01 * ox, ox * 1.0 + 0.01 * oy)
    u, sat = mixer.mix(*want)
    eff = tuple(0.0 if i == failed - 1 else 1.0 for i in range(4))
    t, tx, ty, _ = rotor_wrench(u, P, eff)
    assert not sat and u[failed - 1] == 0.0
    assert (t, tx, ty) == pytest.approx(want)


# ---- detector on typed IMU samples ------------------------------------------------------------
def _samples(failed: int, t_fault: float, n: int, seed: int) -> list[ImuSample]:
    """Gyro at hover: after ``t_fault`` the lost rotor's torque accelerates the body."""
    rng = np.random.default_rng(seed)
    h = P.hover_omega_rad_s
    bias = rng.normal(0.0, 8.7e-3, 3)
    sigma = 3.3937e-4 * math.sqrt(1000.0)
    eff = tuple(0.0 if i == failed - 1 else 1.0 for i in range(4))
    _, tx, ty, _ = rotor_wrench((h, h, h, h), P, eff)
    w = np.zeros(3)
    out = []
    for k in range(n):
        t = k * 1e-3
        if t >= t_fault:
            w += 1e-3 * np.array([tx / P.ixx_kg_m2, ty / P.iyy_kg_m2, 0.0])
        g = w + bias + rng.normal(0.0, sigma, 3)
        out.append(ImuSample(t, (g[0], g[1], g[2]), (0.0, 0.0, -P.gravity_m_s2)))
    return out


@pytest.mark.parametrize("failed", [1, 2, 3, 4])
def test_detector_names_the_lost_rotor_within_the_deadline(failed: int) -> None:
    h = P.hover_omega_rad_s
    mem, cfg = DetectorMemory(), DetectorConfig()
    for s in _samples(failed, 0.5, 800, seed=failed):
        mem = detect_step(s, (h, h, h, h), mem, cfg, P)
    assert mem.failed == failed
    assert mem.detected_at_s is not None and 0.5 <= mem.detected_at_s <= 0.7


def test_detector_quiet_on_noise_and_bias() -> None:
    h = P.hover_omega_rad_s
    mem, cfg = DetectorMemory(), DetectorConfig()
    for s in _samples(1, math.inf, 3000, seed=11):
        mem = detect_step(s, (h, h, h, h), mem, cfg, P)
    assert mem.failed == 0


@pytest.mark.parametrize("failed", [0, 1, 2, 3, 4])
def test_compiled_detector_gives_detect_steps_numbers(failed: int) -> None:
    """The compiled step (the real-time vehicle's) against ``detect_step``: the same memory
    after every sample, exactly, and the same rotor at the same time; commands vary and cross
    the rotor limits, the time steps vary."""
    from flightcore.fast.faultdetect import FastDetector

    rng = np.random.default_rng(40 + failed)
    h = P.hover_omega_rad_s
    cfg = DetectorConfig()
    mem, fast = DetectorMemory(), FastDetector(cfg, P)
    t_fault = 0.4 if failed else math.inf
    for k, s in enumerate(_samples(max(failed, 1), t_fault, 900, seed=failed)):
        s = s._replace(t_s=s.t_s + 2e-4 * rng.random() * (k > 0))
        cmd = tuple(h * (1.0 + 0.05 * rng.normal()) for _ in range(4))
        if k % 97 == 5:
            cmd = (0.0, 1e5, h, h)                      # below and above the rotor limits
        mem = detect_step(s, cmd, mem, cfg, P)          # type: ignore[arg-type]
        fast.step(s, cmd)                               # type: ignore[arg-type]
        assert fast.memory == mem, k
    assert fast.failed == mem.failed and fast.detected_at_s == mem.detected_at_s
    assert (mem.failed == failed) if failed else mem.failed == 0


def test_rotor_loss_scenario_files_round_trip_the_yaw_damping() -> None:
    import tomllib

    from sitl.scenario import parse_scenario, scenario_to_toml
    sc = load_scenario("rotor-loss-helix")
    assert sc.yaw_damping_nm_s_rad == pytest.approx(2.75e-3)
    assert parse_scenario(sc.name, tomllib.loads(scenario_to_toml(sc))) == sc
