"""Flying on three rotors: relaxed hover and reduced-attitude control after a rotor is lost.

A quadrotor that has lost one rotor cannot hold its yaw: the three remaining rotors are used for
thrust and the two tilt torques, and the vehicle spins about a primary axis ``n`` fixed in the
body. The "relaxed hover" (Mueller & D'Andrea 2014) is the equilibrium where the body rates are
constant, ``n`` points along gravity and the yaw torque of the rotors balances the aerodynamic
yaw damping ``-gamma r``. The controller steers ``n`` (the thrust direction, a reduced
attitude: two degrees of freedom) with the two tilt torques, the spin left free; a position loop
on top commands the direction and the thrust.

    relaxed_hover(params, failed, rho)                    -> Equilibrium (closed form)
    ft_position(target_pos, est, mem, cfg, params, dt)    -> (f_des_ned, FtMemory)
    ft_attitude(f_des_ned, est, eq, cfg, params)          -> (thrust_n, tau_x, tau_y)
    ThreeRotorMixer(params, failed).mix(thrust, tx, ty)   -> rotor speed commands

Rotor layout as ``flightcore.params``: 1 aft, 2 right, 3 front, 4 left (FRD); the yaw torque of
rotor i is ``sigma_i kappa f_i`` with sigma = (-1, +1, -1, +1), kappa = d / b.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from flightcore.frames import Vec3, euler_to_dcm
from flightcore.params import VehicleParams

YAW_DAMPING_NM_S_RAD = 2.75e-3
"""Aerodynamic yaw damping gamma [N m s/rad] of Mueller & D'Andrea 2014's vehicle, used for ours
where an airframe does not set it (``flightcore sitl``; the rotor-loss scenarios set it)."""

SPIN_SIGN = (-1.0, 1.0, -1.0, 1.0)
"""Yaw-torque sign of each rotor's drag (eq. 4): +1 for 2/4, -1 for 1/3."""


def rotor_positions_frd(params: VehicleParams) -> tuple[tuple[float, float], ...]:
    """(x, y) of rotors 1..4 in FRD [m]."""
    a = params.arm_length_m
    return ((-a, 0.0), (0.0, a), (a, 0.0), (0.0, -a))


class Equilibrium(NamedTuple):
    """The relaxed hover of a vehicle with rotor ``failed`` lost.

    Attributes
    ----------
    failed : int
        The lost rotor (1..4).
    thrust_n : tuple of 4 float
        Rotor thrusts f_i [N] (0 for the lost rotor): neighbours f, opposite rotor rho f.
    rate_frd_rad_s : Vec3
        Body rates (p, q, r) [rad/s], constant in the equilibrium.
    axis_frd : Vec3
        Primary axis n (unit, body frame): points down in the world in the equilibrium.
    """

    failed: int
    thrust_n: tuple[float, float, float, float]
    rate_frd_rad_s: Vec3
    axis_frd: Vec3

    @property
    def spin_rad_s(self) -> float:
        """|omega| [rad/s]."""
        return math.sqrt(sum(w * w for w in self.rate_frd_rad_s))


def relaxed_hover(params: VehicleParams, failed: int, rho: float = 0.5,
                  iterations: int = 50) -> Equilibrium:
    """Relaxed-hover equilibrium for rotor ``failed`` lost, opposite/neighbour thrust ratio rho.

    With the neighbours at f and the opposite rotor at rho f (Mueller & D'Andrea 2014, sec. IV):

    * yaw:      sigma_n kappa (2 - rho) f = gamma r             -> r
    * roll/pitch: tau = omega x (I omega) - (I_r Omega) omega x z  -> p = -tau_y/K, q = tau_x/K,
      K = r (I_z - I_x) - I_r Omega, Omega = sum sigma_i Omega_i (rotor momentum along -z)
    * vertical: (2 + rho) f |r| / |omega| = m g               -> f (fixed point, |omega|/|r| ~ 1)

    Parameters
    ----------
    params : VehicleParams
        Airframe (needs ``yaw_damping_nm_s_rad`` > 0: without damping the spin is unbounded).
    failed : int
        Lost rotor 1..4.
    rho : float
        Thrust of the rotor opposite the lost one over a neighbour's [-], 0 < rho < 2.
    """
    if failed not in (1, 2, 3, 4):
        raise ValueError(f"failed rotor must be 1..4, got {failed!r}")
    if not 0.0 < rho < 2.0:
        raise ValueError(f"rho must be in (0, 2), got {rho!r}")
    gam = params.yaw_damping_nm_s_rad
    if gam <= 0.0:
        raise ValueError("relaxed hover needs yaw damping (vehicle.yaw_damping_nm_s_rad > 0)")
    b, kappa = params.thrust_coeff_n_s2, params.drag_coeff_nm_s2 / params.thrust_coeff_n_s2
    ix, iz, ir = params.ixx_kg_m2, params.izz_kg_m2, params.rotor_inertia_kg_m2
    k = failed - 1
    opp = (k + 2) % 4
    sigma_n = -SPIN_SIGN[k]
    ox, oy = rotor_positions_frd(params)[opp]
    mg = params.mass_kg * params.gravity_m_s2
    f = mg / (2.0 + rho)
    p = q = r = 0.0
    for _ in range(iterations):
        r = sigma_n * kappa * (2.0 - rho) * f / gam
        big_omega = sigma_n * (2.0 - math.sqrt(rho)) * math.sqrt(f / b)
        kk = r * (iz - ix) - ir * big_omega
        tau_x, tau_y = -oy * rho * f, ox * rho * f
        p, q = -tau_y / kk, tau_x / kk
        f = mg * math.sqrt(p * p + q * q + r * r) / ((2.0 + rho) * abs(r))
    thrusts = [f, f, f, f]
    thrusts[k], thrusts[opp] = 0.0, rho * f
    norm = math.sqrt(p * p + q * q + r * r) * math.copysign(1.0, r)
    return Equilibrium(failed, (thrusts[0], thrusts[1], thrusts[2], thrusts[3]), (p, q, r),
                       (p / norm, q / norm, r / norm))


class ThreeRotorMixer:
    """(thrust, roll torque, pitch torque) -> rotor speeds with rotor ``failed`` commanded to 0.

    The three remaining rotors solve the 3x3 system exactly; the yaw torque is what results.
    Thrusts are clamped to [0, b Omega_max^2] (the limits of the rotors).
    """

    def __init__(self, params: VehicleParams, failed: int) -> None:
        self.failed = failed
        self.alive = tuple(i for i in range(4) if i != failed - 1)
        pos = rotor_positions_frd(params)
        a = np.array([[1.0, 1.0, 1.0],
                      [-pos[i][1] for i in self.alive],
                      [pos[i][0] for i in self.alive]])
        self._inv = tuple(tuple(float(v) for v in row) for row in np.linalg.inv(a))
        self._b = params.thrust_coeff_n_s2
        self._f_max = params.thrust_coeff_n_s2 * params.omega_max_rad_s ** 2

    def mix(self, thrust_n: float, tau_x_nm: float, tau_y_nm: float,
            ) -> tuple[tuple[float, float, float, float], bool]:
        """Rotor speed commands [rad/s] and whether a rotor hit a limit."""
        out = [0.0, 0.0, 0.0, 0.0]
        sat = False
        fmax, b = self._f_max, self._b
        for row, i in zip(self._inv, self.alive, strict=True):
            fi = row[0] * thrust_n + row[1] * tau_x_nm + row[2] * tau_y_nm
            if fi < 0.0 or fi > fmax:
                sat = True
                fi = min(max(fi, 0.0), fmax)
            out[i] = math.sqrt(fi / b)
        return (out[0], out[1], out[2], out[3]), sat


@dataclass(frozen=True, slots=True)
class FtConfig:
    """Gains and limits of the three-rotor controller.

    Attributes
    ----------
    rho : float
        Opposite/neighbour thrust ratio of the relaxed hover aimed at [-] (M&D 2014 use 0.5).
    k_axis_rad_s : float
        Reduced-attitude gain: desired tilt rate per unit axis error [rad/s].
    k_rate_rad_s : float
        Bandwidth of the (p, q) rate loop [rad/s] (below the ~1/tau_motor = 80 rad/s motors).
    kp_pos_s2, kd_pos_s, ki_pos_s3 : float
        Position PID on acceleration [1/s^2, 1/s, 1/s^3].
    integral_max_m_s2 : float
        Clamp of the integral's acceleration [m/s^2].
    tilt_max_rad : float
        Limit of the commanded thrust direction from vertical [rad].
    vel_max_m_s : float
        Clamp of the velocity the position error asks for [m/s].
    """

    rho: float = 0.5
    k_axis_rad_s: float = 6.0
    k_rate_rad_s: float = 25.0
    kp_pos_s2: float = 2.0
    kd_pos_s: float = 2.5
    ki_pos_s3: float = 0.4
    integral_max_m_s2: float = 2.0
    tilt_max_rad: float = 0.35
    vel_max_m_s: float = 1.5


class FtMemory(NamedTuple):
    """Position-loop memory of the three-rotor controller."""

    integral_ned_m_s: Vec3 = (0.0, 0.0, 0.0)


def ft_position(pos_sp_ned_m: Vec3, vel_sp_ned_m_s: Vec3, pos_ned_m: Vec3, vel_ned_m_s: Vec3,
                mem: FtMemory, cfg: FtConfig, params: VehicleParams, dt: float,
                ) -> tuple[Vec3, FtMemory]:
    """Desired specific force f = a - g z_NED [m/s^2] (NED) from a position/velocity setpoint.

    PID on the position error with the error-driven velocity clamped to ``vel_max_m_s`` and the
    result limited to ``tilt_max_rad`` from vertical.
    """
    g = params.gravity_m_s2
    e = [pos_ned_m[i] - pos_sp_ned_m[i] for i in range(3)]
    kp, kd, ki = cfg.kp_pos_s2, cfg.kd_pos_s, cfg.ki_pos_s3
    # P as a velocity demand kp/kd e, clamped: bounded approach speed.
    vd = [vel_sp_ned_m_s[i] - kp / kd * e[i] for i in range(3)]
    vn = math.sqrt(sum(v * v for v in vd))
    if vn > cfg.vel_max_m_s:
        vd = [v * cfg.vel_max_m_s / vn for v in vd]
    integ = list(mem.integral_ned_m_s)
    acc = []
    for i in range(3):
        integ[i] += e[i] * dt
        lim = cfg.integral_max_m_s2 / ki if ki > 0 else 0.0
        integ[i] = min(max(integ[i], -lim), lim)
        acc.append(kd * (vd[i] - vel_ned_m_s[i]) - ki * integ[i])
    fx, fy, fz = acc[0], acc[1], min(acc[2] - g, -0.3 * g)
    horiz = math.hypot(fx, fy)
    max_h = -fz * math.tan(cfg.tilt_max_rad)
    if horiz > max_h:
        fx, fy = fx * max_h / horiz, fy * max_h / horiz
    return (fx, fy, fz), FtMemory((integ[0], integ[1], integ[2]))


def ft_attitude(f_des_ned: Vec3, euler_rad: Vec3, rate_frd_rad_s: Vec3,
                rotor_speed_rad_s: tuple[float, float, float, float], eq: Equilibrium,
                cfg: FtConfig, params: VehicleParams, thrust_per_mass: float | None = None,
                ) -> tuple[float, float, float]:
    """Reduced-attitude step: (thrust [N], tau_x [N m], tau_y [N m]) to align n with -f_des.

    The primary axis n (body) should point along -f_des in the world. The desired body rate is
    the measured spin along n plus ``k_axis (n x n_des)`` (which turns n towards n_des); the
    (p, q) rate loop inverts the gyroscopic coupling of the spinning body,
    ``I_x p' = tau_x - K q``, ``I_y q' = tau_y + K p``, K = r (I_z - I_x) - I_r Omega.
    """
    ix, iy, iz, ir = params.ixx_kg_m2, params.iyy_kg_m2, params.izz_kg_m2, \
        params.rotor_inertia_kg_m2
    fn = math.sqrt(f_des_ned[0] ** 2 + f_des_ned[1] ** 2 + f_des_ned[2] ** 2)
    R = euler_to_dcm(*euler_rad)
    nw = (-f_des_ned[0] / fn, -f_des_ned[1] / fn, -f_des_ned[2] / fn)
    # n_des in body: R^T n_w.
    nd = (R[0] * nw[0] + R[3] * nw[1] + R[6] * nw[2],
          R[1] * nw[0] + R[4] * nw[1] + R[7] * nw[2],
          R[2] * nw[0] + R[5] * nw[1] + R[8] * nw[2])
    n = eq.axis_frd
    p, q, r = rate_frd_rad_s
    e = _cross(n, nd)
    # d(n_des)/dt in body = -omega x n_des (n_des fixed in the world): feed-forward of e'.
    dnd = _cross(rate_frd_rad_s, nd)
    de = _cross(n, (-dnd[0], -dnd[1], -dnd[2]))
    s = p * n[0] + q * n[1] + r * n[2]
    k, kr = cfg.k_axis_rad_s, cfg.k_rate_rad_s
    p_d, q_d = s * n[0] + k * e[0], s * n[1] + k * e[1]
    w = rotor_speed_rad_s
    big_omega = -w[0] + w[1] - w[2] + w[3]
    kk = r * (iz - ix) - ir * big_omega
    vx = kr * (p_d - p) + k * de[0]
    vy = kr * (q_d - q) + k * de[1]
    tpm = thrust_per_mass or 1.0 / params.mass_kg
    thrust = fn / tpm / max(n[2], 0.5)
    return thrust, ix * vx + kk * q, iy * vy - kk * p


def _cross(a: Vec3, b: Vec3) -> Vec3:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])
