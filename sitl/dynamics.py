"""The paper's nonlinear quadrotor model (eq. 1/4/6) as a pure function over plain floats.

State ``x`` (12 floats), in the order of the paper's eq. (2)::

    0 x_n   1 vx_n   2 y_e   3 vy_e   4 z_d   5 vz_d      position [m] / velocity [m/s], NED
    6 roll  7 p      8 pitch 9 q      10 yaw  11 r        ZYX Euler [rad] / FRD body rate [rad/s]

The input ``u`` is the four actual rotor speeds Omega_1..4 [rad/s]; the motors that turn speed
commands into them are ``sitl.motors`` (first-order lag with limits).

Differences from the paper, on purpose (see DESIGN.md):

* The rate slots hold body rates p, q, r, not Euler-angle rates. Eq. (1) is the rigid-body Euler
  equation with (phi', theta', psi') written for (p, q, r), which is only exact at hover; we
  integrate the exact ZYX kinematics so a torque-free spin conserves angular momentum.
* Eq. (1)'s "I_x/I_x theta' Omega" is the rotor term I_r/I_x. Its sign comes from
  -omega x h with the rotor angular momentum h = -I_r Omega z_FRD implied by eq. (4)'s yaw sign
  (rotors 1/3 spin +z, 2/4 spin -z): p' gets +I_r q Omega / I_x and q' gets -I_r p Omega / I_y.
  The paper prints both with a minus sign; that would make the gyroscopic torque do work.
* U2, U3 are multiplied by the arm length l, and the motor reaction to rotor acceleration
  (I_r dOmega_i/dt) is part of the yaw torque.
* Aerodynamic yaw damping -gamma r (``yaw_damping_nm_s_rad``, Mueller & D'Andrea 2014): what
  bounds the yaw rate of a vehicle that has lost a rotor and spins. Zero at r = 0.
* A rotor's effectiveness (exogenous input) scales its angular momentum and reaction torque as
  well as its thrust and drag: effectiveness 0 is a rotor that has lost its propeller.

The exogenous input ``w`` (held over one step) is (force_ned_n[3], torque_frd_nm[3],
wind_ned_m_s[3], rotor_eff[4]): external force/torque, air velocity and per-rotor thrust/torque
effectiveness (0 = failed rotor).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from functools import lru_cache

from flightcore.params import VehicleParams

State = tuple[float, ...]
Rotors = tuple[float, float, float, float]
N_STATE = 12
NO_ROTOR_ACCEL: Rotors = (0.0, 0.0, 0.0, 0.0)
NO_EXO: tuple[float, ...] = (0.0,) * 9 + (1.0, 1.0, 1.0, 1.0)
"""Exogenous input with no disturbance, no wind and four healthy rotors."""


def rotor_wrench(omega: tuple[float, float, float, float], params: VehicleParams,
                 eff: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0),
                 ) -> tuple[float, float, float, float]:
    """Eq. (4): total thrust U1 [N] and body torques (roll, pitch, yaw) [N m] from rotor speeds."""
    b, d, arm = params.thrust_coeff_n_s2, params.drag_coeff_nm_s2, params.arm_length_m
    s1, s2, s3, s4 = (e * w * w for e, w in zip(eff, omega, strict=True))
    return (b * (s1 + s2 + s3 + s4), arm * b * (s4 - s2), arm * b * (s3 - s1),
            d * (-s1 + s2 - s3 + s4))


def f(x: State, u: Rotors, w: tuple[float, ...] = NO_EXO, *, params: VehicleParams,
      du: Rotors = NO_ROTOR_ACCEL) -> State:
    """Time derivative of the rigid-body state (eq. 1/6 with the corrections above).

    Parameters
    ----------
    x : sequence of 12 float
        State (see module docstring).
    u : tuple of 4 float
        Rotor speeds Omega_1..4 [rad/s] (the motor output, not the command).
    w : tuple of 13 float
        Exogenous input: force NED [N], torque FRD [N m], wind NED [m/s], rotor effectiveness [-].
    params : VehicleParams
        The plant's parameters (possibly perturbed from the controller's).
    du : tuple of 4 float
        Rotor accelerations dOmega_i/dt [rad/s^2], for the motor reaction torque I_r dOmega/dt.

    Returns
    -------
    tuple of 12 float
        dx/dt.
    """
    return make_derivative(params)(x, u, w, du)


@lru_cache(maxsize=32)
def make_derivative(params: VehicleParams) -> Callable[..., State]:
    """``f`` with ``params`` bound: ``deriv(x, u, w, du) -> dx/dt`` (the integrators' hot path).

    Binding the constants as locals of a closure saves the ~20 attribute lookups per call.
    """
    P = params
    b, d, ir, arm = P.thrust_coeff_n_s2, P.drag_coeff_nm_s2, P.rotor_inertia_kg_m2, P.arm_length_m
    m, c, g = P.mass_kg, P.linear_drag_n_s_m, P.gravity_m_s2
    gam = P.yaw_damping_nm_s_rad
    ixx, iyy, izz = P.ixx_kg_m2, P.iyy_kg_m2, P.izz_kg_m2
    cos, sin = math.cos, math.sin

    def deriv(x: State, u: Rotors, w: tuple[float, ...], du: Rotors) -> State:
        _, vx, _, vy, _, vz, roll, p, pitch, q, yaw, r = x
        w1, w2, w3, w4 = u
        dw1, dw2, dw3, dw4 = du
        e1, e2, e3, e4 = w[9], w[10], w[11], w[12]
        s1, s2 = e1 * w1 * w1, e2 * w2 * w2
        s3, s4 = e3 * w3 * w3, e4 * w4 * w4
        thrust = b * (s1 + s2 + s3 + s4)
        tau_x = arm * b * (s4 - s2) + w[3]
        tau_y = arm * b * (s3 - s1) + w[4]
        tau_z = (d * (-s1 + s2 - s3 + s4) + ir * (e2 * dw2 + e4 * dw4 - e1 * dw1 - e3 * dw3)
                 + w[5] - gam * r)
        big_omega = e2 * w2 + e4 * w4 - e1 * w1 - e3 * w3

        cf, sf = cos(roll), sin(roll)
        ct, st = cos(pitch), sin(pitch)
        cp, sp = cos(yaw), sin(yaw)
        # Thrust acts along -z_FRD: a = R (0, 0, -U1)/m + g z_NED + drag + external (eq. 1).
        ax = (-(cf * st * cp + sf * sp) * thrust - c * (vx - w[6]) + w[0]) / m
        ay = (-(cf * st * sp - sf * cp) * thrust - c * (vy - w[7]) + w[1]) / m
        az = g + (-(cf * ct) * thrust - c * (vz - w[8]) + w[2]) / m

        dp = (q * r * (iyy - izz) + ir * q * big_omega + tau_x) / ixx
        dq = (p * r * (izz - ixx) - ir * p * big_omega + tau_y) / iyy
        dr = (p * q * (ixx - iyy) + tau_z) / izz

        qs_rc = q * sf + r * cf
        return (vx, ax, vy, ay, vz, az, p + qs_rc * st / ct, dp, q * cf - r * sf, dq,
                qs_rc / ct, dr)

    return deriv


def hover_state(params: VehicleParams, *, pos_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0),
                yaw_rad: float = 0.0) -> State:
    """Rigid-body state at rest at ``pos_ned_m``; with rotors at ``hover_rotors`` it is an
    equilibrium."""
    del params
    return rest_state(pos_ned_m=pos_ned_m, yaw_rad=yaw_rad)


def hover_rotors(params: VehicleParams) -> Rotors:
    """Rotor speeds that carry the weight [rad/s]."""
    wh = params.hover_omega_rad_s
    return (wh, wh, wh, wh)


def rest_state(*, pos_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0),
               yaw_rad: float = 0.0) -> State:
    """At rest (no velocity, level, no rates) at ``pos_ned_m`` with heading ``yaw_rad``."""
    n, e, dn = pos_ned_m
    return (n, 0.0, e, 0.0, dn, 0.0, 0.0, 0.0, 0.0, 0.0, yaw_rad, 0.0)
