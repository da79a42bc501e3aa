"""The cascade as pure functions, one per stage, with controller memory passed in and out.

    position_stage(target, est, mem, gains, params, dt) -> (AttitudeTarget, PositionMemory)
    attitude_stage(att_target, est, gains, params, t)   -> (thrust_n, torque_frd_nm)
    mixer.mix(thrust, torque, params)                    -> rotor speeds

Frames: NED world, FRD body; quaternions (w, x, y, z) rotate FRD to NED.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from flightcore.config import ControllerKind
from flightcore.design import Gains
from flightcore.frames import Quat, Vec3, euler_to_dcm, euler_to_quat, quat_to_euler, wrap_pi
from flightcore.params import VehicleParams
from flightcore.trajectory import ZERO, FlatRef


class Estimate(NamedTuple):
    """What the controller knows of the vehicle (from the estimator or the simulator)."""

    pos_ned_m: Vec3
    vel_ned_m_s: Vec3
    euler_rad: Vec3                       # roll, pitch, yaw (ZYX)
    rate_frd_rad_s: Vec3                  # body rates p, q, r
    specific_force_frd_m_s2: Vec3 = (0.0, 0.0, 0.0)   # accelerometer reading
    rotor_speed_rad_s: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)


class PositionTarget(NamedTuple):
    """A position-loop setpoint; ``None`` means the quantity is not controlled (MAVLink masks).

    Feed-forward terms (acceleration, jerk, yaw rate) default to zero when absent.
    """

    pos_ned_m: Vec3 | None = None
    vel_ned_m_s: Vec3 | None = None
    acc_ned_m_s2: Vec3 | None = None
    jerk_ned_m_s3: Vec3 = ZERO
    yaw_rad: float | None = None
    yaw_rate_rad_s: float | None = None

    @classmethod
    def from_ref(cls, ref: FlatRef) -> PositionTarget:
        """Full setpoint from a trajectory sample (position, velocity, acceleration, jerk)."""
        return cls(ref.pos_ned_m, ref.vel_ned_m_s, ref.acc_ned_m_s2, ref.jerk_ned_m_s3,
                   ref.yaw_rad, ref.yaw_rate_rad_s)


class AttitudeTarget(NamedTuple):
    """Attitude-loop setpoint: orientation (None for rates only), body-rate feed-forward, thrust."""

    q_ned_frd: Quat | None
    rate_frd_rad_s: Vec3
    thrust_n: float
    time_s: float = 0.0                   # when it was issued (for propagation with the rates)


class PositionMemory(NamedTuple):
    """State of the position loop carried between calls."""

    integral_ned_m_s: Vec3 = (0.0, 0.0, 0.0)       # integral of position error [m s]
    thrust_per_mass: float | None = None           # estimate of (b_true/b_model)/m [1/kg]
    saturated: bool = False
    disturbance_ned_m_s2: Vec3 = (0.0, 0.0, 0.0)   # measured external acceleration (filtered)


class StageOutput(NamedTuple):
    """Attitude target plus diagnostics from one position step."""

    target: AttitudeTarget
    memory: PositionMemory
    acc_cmd_ned_m_s2: Vec3 = (0.0, 0.0, 0.0)


def position_stage(target: PositionTarget, est: Estimate, mem: PositionMemory, gains: Gains,
                   params: VehicleParams, dt: float, t: float) -> StageOutput:
    """One position-loop step: setpoint and estimate to an attitude/thrust target."""
    if gains.config.kind is ControllerKind.PAPER:
        return _paper_position(target, est, mem, gains, params, t)
    return _default_position(target, est, mem, gains, params, dt, t)


def _errors(target: PositionTarget, est: Estimate) -> tuple[Vec3, Vec3, Vec3]:
    """Position error, velocity error and acceleration feed-forward (zeros where uncontrolled)."""
    p, v = est.pos_ned_m, est.vel_ned_m_s
    e = ZERO if target.pos_ned_m is None else _sub(p, target.pos_ned_m)
    vref = target.vel_ned_m_s or ZERO
    ev = ZERO if target.pos_ned_m is None and target.vel_ned_m_s is None else _sub(v, vref)
    return e, ev, target.acc_ned_m_s2 or ZERO


def _yaw_setpoint(target: PositionTarget, est: Estimate, dt: float) -> tuple[float, float]:
    yaw_rate = target.yaw_rate_rad_s or 0.0
    if target.yaw_rad is not None:
        return target.yaw_rad, yaw_rate
    return est.euler_rad[2] + yaw_rate * dt, yaw_rate


def _paper_position(target: PositionTarget, est: Estimate, mem: PositionMemory, gains: Gains,
                    params: VehicleParams, t: float) -> StageOutput:
    """Eq. (13)/(14): LQR on (error, error rate) per axis, hover inversion, no feed-forward."""
    e, ev, _ = _errors(target, est)
    g, m = params.gravity_m_s2, params.mass_kg
    kx, ky, kz = gains.k_x, gains.k_y, gains.k_z
    pitch_w = -(kx[0] * e[0] + kx[1] * ev[0])       # x'' = -g theta
    roll_w = -(ky[0] * e[1] + ky[1] * ev[1])        # y'' = +g phi
    u_z = -(kz[0] * e[2] + kz[1] * ev[2])           # z'' = u_z = g - U1/m
    yaw_d, _ = _yaw_setpoint(target, est, 0.0)
    # Express the world-frame tilt in the heading frame (identity at the paper's psi = 0).
    a_n, a_e = -g * pitch_w, g * roll_w
    cy, sy = math.cos(est.euler_rad[2]), math.sin(est.euler_rad[2])
    pitch = -(a_n * cy + a_e * sy) / g
    roll = (-a_n * sy + a_e * cy) / g
    lim = gains.config.tilt_max_rad
    pitch, roll = max(-lim, min(lim, pitch)), max(-lim, min(lim, roll))
    thrust = max(0.0, m * (g - u_z))
    att = AttitudeTarget(euler_to_quat(roll, pitch, yaw_d), (0.0, 0.0, 0.0), thrust, t)
    return StageOutput(att, mem, (a_n, a_e, u_z))


def _default_position(target: PositionTarget, est: Estimate, mem: PositionMemory,
                      gains: Gains, params: VehicleParams, dt: float, t: float) -> StageOutput:
    """LQI with feed-forward, thrust/mass adaptation, exact thrust-vector and tilt inversion."""
    cfg = gains.config
    g = params.gravity_m_s2
    e, ev, aff = _errors(target, est)

    # Thrust-per-mass estimate from the accelerometer along z_FRD and the rotor speeds.
    tpm = mem.thrust_per_mass if mem.thrust_per_mass is not None else 1.0 / params.mass_kg
    if cfg.mass_adapt_tau_s > 0.0:
        w = est.rotor_speed_rad_s
        thrust_model = params.thrust_coeff_n_s2 * (w[0]**2 + w[1]**2 + w[2]**2 + w[3]**2)
        if thrust_model > 0.3 * params.mass_kg * g and not mem.saturated:
            # The accelerometer's z also sees the airframe drag -c v / m along body z: take the
            # model's share out so the estimate is of thrust only.
            roll, pitch, yaw = est.euler_rad
            cf, sf, ct, st = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
            cy, sy = math.cos(yaw), math.sin(yaw)
            v = est.vel_ned_m_s
            drag_z = -params.linear_drag_n_s_m / params.mass_kg * (
                (cf * st * cy + sf * sy) * v[0] + (cf * st * sy - sf * cy) * v[1] + cf * ct * v[2])
            sample = -(est.specific_force_frd_m_s2[2] - drag_z) / thrust_model
            if 0.75 * tpm < sample < 1.25 * tpm:        # ignore impulsive outliers (pulses)
                tpm += (sample - tpm) * min(1.0, dt / cfg.mass_adapt_tau_s)

    dist = _external_acceleration(est, mem, tpm, cfg.accel_feedback_tau_s, params, dt)

    # Clamp the error vector (bounded approach speed); integrate only near the setpoint.
    integ = mem.integral_ned_m_s
    emax = cfg.error_max_m
    enorm = math.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2])
    if emax > 0.0 and enorm > emax:
        e = (e[0] * emax / enorm, e[1] * emax / enorm, e[2] * emax / enorm)
    if enorm < cfg.integral_band_m and not mem.saturated and target.pos_ned_m is not None:
        integ = (integ[0] + e[0] * dt, integ[1] + e[1] * dt, integ[2] + e[2] * dt)
    # Airframe drag feed-forward from the model (F = -c v): the reference velocity's drag.
    drag = params.linear_drag_n_s_m / params.mass_kg
    vref = target.vel_ned_m_s
    if drag > 0.0 and vref is not None:
        aff = (aff[0] + drag * vref[0], aff[1] + drag * vref[1], aff[2] + drag * vref[2])
    ks = (gains.k_x, gains.k_y, gains.k_z)
    imax = cfg.integral_max_m_s2
    acc = []
    new_int = []
    for axis in range(3):
        k = ks[axis]
        ki_term = k[0] * integ[axis]
        if k[0] > 0 and abs(ki_term) > imax:        # clamp (and stop winding)
            ki_term = math.copysign(imax, ki_term)
            new_int.append(ki_term / k[0])
        else:
            new_int.append(integ[axis])
        acc.append(aff[axis] - ki_term - k[1] * e[axis] - k[2] * ev[axis] - dist[axis])

    # Desired specific force f = a - g z; thrust axis z_b = -f/|f|; tilt limit on f.
    fx, fy, fz = acc[0], acc[1], acc[2] - g
    fz = min(fz, -0.1 * g)                          # never command thrust downwards
    horiz = math.hypot(fx, fy)
    max_h = -fz * math.tan(cfg.tilt_max_rad)
    saturated = horiz > max_h
    if saturated:
        fx, fy = fx * max_h / horiz, fy * max_h / horiz
    norm = math.sqrt(fx * fx + fy * fy + fz * fz)
    thrust = norm / tpm
    if thrust > 0.95 * params.max_thrust_n:
        saturated = True
    zb = (-fx / norm, -fy / norm, -fz / norm)

    yaw_d, yaw_rate = _yaw_setpoint(target, est, dt)
    xb, yb, q_d = _axes_attitude(zb, yaw_d)

    # Body-rate feed-forward from the reference jerk (differential flatness).
    j = target.jerk_ned_m_s3
    zj = zb[0] * j[0] + zb[1] * j[1] + zb[2] * j[2]
    dzb = tuple(-(ji - zj * zi) / norm for ji, zi in zip(j, zb, strict=True))
    q_ff = sum(a * b for a, b in zip(xb, dzb, strict=True))
    p_ff = -sum(a * b for a, b in zip(yb, dzb, strict=True))
    roll_d, pitch_d, _ = quat_to_euler(q_d)
    cr = math.cos(roll_d)
    r_ff = (yaw_rate * math.cos(pitch_d) - q_ff * math.sin(roll_d)) / cr if abs(cr) > 1e-3 else 0.0

    att = AttitudeTarget(q_d, (p_ff, q_ff, r_ff), thrust, t)
    return StageOutput(att, PositionMemory((new_int[0], new_int[1], new_int[2]), tpm, saturated,
                                           dist), (acc[0], acc[1], acc[2]))


def thrust_axis_attitude(zb: Vec3, yaw_rad: float) -> Quat:
    """The attitude whose body z axis is the unit vector ``zb`` (NED, pointing down through
    the vehicle: the thrust pushes along -zb) with the heading ``yaw_rad`` [rad]: body y is
    perpendicular to zb and to the heading direction (as the default position stage builds
    its target)."""
    return _axes_attitude(zb, yaw_rad)[2]


def _axes_attitude(zb: Vec3, yaw_rad: float) -> tuple[Vec3, Vec3, Quat]:
    xc = (math.cos(yaw_rad), math.sin(yaw_rad), 0.0)
    yb = _unit(_cross(zb, xc))
    xb = _cross(yb, zb)
    q_d = _dcm_to_quat((xb[0], yb[0], zb[0], xb[1], yb[1], zb[1], xb[2], yb[2], zb[2]))
    return xb, yb, q_d


def _external_acceleration(est: Estimate, mem: PositionMemory, tpm: float, tau_s: float,
                           params: VehicleParams, dt: float) -> Vec3:
    """Low-passed external acceleration [m/s^2] (NED): R f_meas - R (0, 0, -tpm T) + c v / m.

    The accelerometer's specific force minus the rotors' thrust (from the measured rotor speeds
    and the adapted thrust/mass) and the drag model leaves what pushes the vehicle from outside
    (force disturbances, wind). Zero when ``tau_s`` is 0 or the rotors are near idle.
    """
    w = est.rotor_speed_rad_s
    thrust_model = params.thrust_coeff_n_s2 * (w[0]**2 + w[1]**2 + w[2]**2 + w[3]**2)
    if tau_s <= 0.0 or thrust_model < 0.3 * params.mass_kg * params.gravity_m_s2:
        return (0.0, 0.0, 0.0)
    sf = est.specific_force_frd_m_s2
    R = euler_to_dcm(*est.euler_rad)
    bx, by, bz = sf[0], sf[1], sf[2] + tpm * thrust_model
    c = params.linear_drag_n_s_m / params.mass_kg
    v = est.vel_ned_m_s
    d = (R[0] * bx + R[1] * by + R[2] * bz + c * v[0],
         R[3] * bx + R[4] * by + R[5] * bz + c * v[1],
         R[6] * bx + R[7] * by + R[8] * bz + c * v[2])
    a = min(1.0, dt / tau_s)
    m = mem.disturbance_ned_m_s2
    return (m[0] + a * (d[0] - m[0]), m[1] + a * (d[1] - m[1]), m[2] + a * (d[2] - m[2]))


def attitude_stage(att: AttitudeTarget, est: Estimate, gains: Gains, params: VehicleParams,
                   t: float) -> tuple[float, Vec3]:
    """One attitude-loop step: attitude target and estimate to the wrench.

    Returns the collective thrust [N] and body torques [N m] (FRD). The ``default`` cascade
    applies only the part of the commanded thrust along the current body z axis (as PX4 does),
    so a vehicle that has not tilted yet does not climb on thrust meant for the tilt.
    """
    cfg = gains.config
    ix, iy, iz = params.ixx_kg_m2, params.iyy_kg_m2, params.izz_kg_m2
    p, q, r = est.rate_frd_rad_s
    if cfg.kind is ControllerKind.PAPER:
        # Eq. (15-17) with the roll/pitch pairing fixed: PD on Euler errors, no rate target.
        roll, pitch, yaw = est.euler_rad
        if att.q_ned_frd is None:
            er = ep = ey = 0.0
        else:
            rd, pd, yd = quat_to_euler(att.q_ned_frd)
            er, ep, ey = wrap_pi(rd - roll), wrap_pi(pd - pitch), wrap_pi(yd - yaw)
        wd = att.rate_frd_rad_s
        ux = cfg.kp_roll * er + cfg.kd_roll * (wd[0] - p)
        uy = cfg.kp_pitch * ep + cfg.kd_pitch * (wd[1] - q)
        uz = cfg.kp_yaw * ey + cfg.kd_yaw * (wd[2] - r)
        if cfg.pd_in_torque_units:
            return att.thrust_n, (ux, uy, uz)
        return att.thrust_n, (ix * ux, iy * uy, iz * uz)

    # Geometric PD on SO(3) with body-rate feed-forward and gyroscopic compensation w x I w.
    gx, gy, gz = (iz - iy) * q * r, (ix - iz) * r * p, (iy - ix) * p * q
    pd_, qd_, rd_ = att.rate_frd_rad_s
    if att.q_ned_frd is None:                      # body-rate setpoint only
        return att.thrust_n, (ix * -cfg.kd_roll * (p - pd_) + gx,
                              iy * -cfg.kd_pitch * (q - qd_) + gy,
                              iz * -cfg.kd_yaw * (r - rd_) + gz)
    dw, dx, dy, dz = _propagate(att.q_ned_frd, att.rate_frd_rad_s, t - att.time_s)
    cw, cx, cy, cz = euler_to_quat(*est.euler_rad)
    # Error q_e = q_d^-1 (x) q: rotation from the desired to the current body frame.
    ew = dw * cw + dx * cx + dy * cy + dz * cz
    ex = dw * cx - dx * cw - dy * cz + dz * cy
    ey = dw * cy + dx * cz - dy * cw - dz * cx
    ez = dw * cz - dx * cy + dy * cx - dz * cw
    if ew < 0.0:                                   # shortest rotation
        ew, ex, ey, ez = -ew, -ex, -ey, -ez
    # Desired rates in the current body frame: rotate w_d by q_e^-1 (v' = v - 2w(e x v) + ...).
    tx = 2.0 * (ey * rd_ - ez * qd_)
    ty = 2.0 * (ez * pd_ - ex * rd_)
    tz = 2.0 * (ex * qd_ - ey * pd_)
    wbx = pd_ - ew * tx + (ey * tz - ez * ty)
    wby = qd_ - ew * ty + (ez * tx - ex * tz)
    wbz = rd_ - ew * tz + (ex * ty - ey * tx)
    # PD written as a rate loop: w_sp = w_d - (kp/kd) e_R, clamped to the rate limit; then
    # torque = I kd (w_sp - w) + w x I w. Same law as PD while the clamp is inactive.
    sp = (wbx - cfg.kp_roll / cfg.kd_roll * 2.0 * ex,
          wby - cfg.kp_pitch / cfg.kd_pitch * 2.0 * ey,
          wbz - cfg.kp_yaw / cfg.kd_yaw * 2.0 * ez)
    lim = cfg.rate_max_rad_s
    if lim > 0.0:
        n = math.sqrt(sp[0] * sp[0] + sp[1] * sp[1] + sp[2] * sp[2])
        if n > lim:
            sp = (sp[0] * lim / n, sp[1] * lim / n, sp[2] * lim / n)
    # z_b(current) . z_b(desired) = 1 - 2 (ex^2 + ey^2) for the error quaternion.
    thrust = att.thrust_n * max(0.0, 1.0 - 2.0 * (ex * ex + ey * ey))
    return thrust, (ix * cfg.kd_roll * (sp[0] - p) + gx,
                    iy * cfg.kd_pitch * (sp[1] - q) + gy,
                    iz * cfg.kd_yaw * (sp[2] - r) + gz)


def _propagate(q: Quat, w: Vec3, dt: float) -> Quat:
    """q advanced by body rate ``w`` [rad/s] for ``dt`` [s]."""
    if dt <= 0.0 or (w[0] == 0.0 and w[1] == 0.0 and w[2] == 0.0):
        return q
    h = 0.5 * dt
    r = _qmul(q, (1.0, w[0] * h, w[1] * h, w[2] * h))
    n = math.sqrt(sum(c * c for c in r))
    return (r[0] / n, r[1] / n, r[2] / n, r[3] / n)


def _qmul(a: Quat, b: Quat) -> Quat:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw)


def _sub(a: Vec3, b: Vec3) -> Vec3:
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def _cross(a: Vec3, b: Vec3) -> Vec3:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _unit(a: Vec3) -> Vec3:
    n = math.sqrt(a[0] ** 2 + a[1] ** 2 + a[2] ** 2)
    return (a[0] / n, a[1] / n, a[2] / n)


def _dcm_to_quat(R: tuple[float, ...]) -> Quat:
    """Quaternion of a row-major rotation matrix (Shepperd's method)."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = R
    tr = r00 + r11 + r22
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        return (0.25 * s, (r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s)
    if r00 > r11 and r00 > r22:
        s = 2.0 * math.sqrt(1.0 + r00 - r11 - r22)
        return ((r21 - r12) / s, 0.25 * s, (r01 + r10) / s, (r02 + r20) / s)
    if r11 > r22:
        s = 2.0 * math.sqrt(1.0 + r11 - r00 - r22)
        return ((r02 - r20) / s, (r01 + r10) / s, 0.25 * s, (r12 + r21) / s)
    s = 2.0 * math.sqrt(1.0 + r22 - r00 - r11)
    return ((r10 - r01) / s, (r02 + r20) / s, (r12 + r21) / s, 0.25 * s)
