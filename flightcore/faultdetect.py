"""Rotor-failure detection from what the vehicle measures: rotor commands vs the gyro.

The detector predicts the roll/pitch torque the commanded rotor speeds should produce (through
the motor lag model) and compares it with the torque the gyro shows, ``I omega' + omega x I
omega`` (omega' from differenced gyro samples); their difference is low-passed. Losing rotor i
removes its torque ``(-y_i, x_i) f_i``; the residual then points along ``(y_i, -x_i)`` with a
size near the rotor's predicted thrust times the arm. Rotor i is declared failed when the
residual's share along its signature exceeds ``ratio`` of that size (at least
``min_torque_nm``), with little residual across it, for ``persist_s``; both thresholds grow by
``model_error_ratio`` of the predicted torque (inertia and rotor-constant errors).

    detect_step(sample, rotor_cmd, mem, cfg, params) -> DetectorMemory

No plant state is read: the inputs are the IMU sample and the controller's own commands.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from flightcore.estimator.measurements import ImuSample
from flightcore.frames import Vec3
from flightcore.params import VehicleParams
from flightcore.rotorloss import rotor_positions_frd


@dataclass(frozen=True, slots=True)
class DetectorConfig:
    """Thresholds of the rotor-failure detector.

    Attributes
    ----------
    filter_tau_s : float
        Low-pass time constant applied to the measured and predicted torques [s].
    ratio : float
        Residual along a rotor's signature, as a fraction of its predicted torque, to count [-].
    cross_ratio : float
        Largest residual across the signature, same units [-].
    persist_s : float
        Time the condition must hold [s].
    min_thrust_ratio : float
        Detection runs only while the commanded thrust exceeds this fraction of the weight [-].
    model_error_ratio : float
        Share of the predicted tilt torque's size the model may be wrong by (inertia and rotor
        constant errors of +-10 % each): added to the threshold [-].
    min_torque_nm : float
        Smallest threshold [N m]: a rotor near idle is declared once the controller asks more.
    """

    filter_tau_s: float = 0.01
    ratio: float = 0.5
    cross_ratio: float = 0.5
    persist_s: float = 0.02
    min_thrust_ratio: float = 0.5
    model_error_ratio: float = 0.3
    min_torque_nm: float = 0.06


class DetectorMemory(NamedTuple):
    """Detector state between samples."""

    t_s: float | None = None
    gyro_frd_rad_s: Vec3 = (0.0, 0.0, 0.0)
    rotor_model_rad_s: tuple[float, float, float, float] | None = None
    residual_nm: tuple[float, float] = (0.0, 0.0)      # filtered (tau_x, tau_y) residual
    since_s: tuple[float | None, ...] = (None, None, None, None)
    failed: int = 0                                      # 0 = none, else rotor 1..4
    detected_at_s: float | None = None


def detect_step(s: ImuSample, rotor_cmd_rad_s: tuple[float, float, float, float],
                mem: DetectorMemory, cfg: DetectorConfig, params: VehicleParams,
                ) -> DetectorMemory:
    """Advance the detector by one IMU sample (latched once a rotor is declared failed)."""
    if mem.failed or mem.t_s is None:
        if mem.failed:
            return mem
        return mem._replace(t_s=s.t_s, gyro_frd_rad_s=s.gyro_frd_rad_s,
                            rotor_model_rad_s=rotor_cmd_rad_s)
    dt = s.t_s - mem.t_s
    if dt <= 0.0:
        return mem
    P = params
    # Motor model: the rotor speeds the commands should have produced (first-order lag).
    a_up = math.exp(-dt / P.motor_tau_up_s)
    a_dn = math.exp(-dt / P.motor_tau_down_s)
    prev = mem.rotor_model_rad_s or rotor_cmd_rad_s
    lo, hi = P.omega_min_rad_s, P.omega_max_rad_s
    model = []
    for w, c in zip(prev, rotor_cmd_rad_s, strict=True):
        c = min(max(c, lo), hi)
        model.append(c + (w - c) * (a_up if c > w else a_dn))
    b, arm = P.thrust_coeff_n_s2, P.arm_length_m
    f = [b * w * w for w in model]
    tau_x_model, tau_y_model = arm * (f[3] - f[1]), arm * (f[2] - f[0])
    g0, g1 = mem.gyro_frd_rad_s, s.gyro_frd_rad_s
    p, q, r = (0.5 * (a + c) for a, c in zip(g0, g1, strict=True))
    ix, iy, iz = P.ixx_kg_m2, P.iyy_kg_m2, P.izz_kg_m2
    big_omega = -model[0] + model[1] - model[2] + model[3]
    ir = P.rotor_inertia_kg_m2
    # I w' = tau - w x I w + gyroscopic(rotors): what the torque must have been.
    tau_x_meas = ix * (g1[0] - g0[0]) / dt - (q * r * (iy - iz) + ir * q * big_omega)
    tau_y_meas = iy * (g1[1] - g0[1]) / dt - (p * r * (iz - ix) - ir * p * big_omega)
    a = min(1.0, dt / cfg.filter_tau_s)
    rx = mem.residual_nm[0] + a * ((tau_x_meas - tau_x_model) - mem.residual_nm[0])
    ry = mem.residual_nm[1] + a * ((tau_y_meas - tau_y_model) - mem.residual_nm[1])
    since = list(mem.since_s)
    active = sum(f) > cfg.min_thrust_ratio * P.mass_kg * P.gravity_m_s2
    slack = cfg.model_error_ratio * math.hypot(tau_x_model, tau_y_model)
    failed, at = 0, None
    for i, (x_i, y_i) in enumerate(rotor_positions_frd(P)):
        size = f[i] * arm
        along = (rx * y_i - ry * x_i) / arm            # residual along (y_i, -x_i)/l
        across = (rx * x_i + ry * y_i) / arm
        hit = active and along > max(cfg.ratio * size, cfg.min_torque_nm) + slack and \
            abs(across) < cfg.cross_ratio * size + slack
        if not hit:
            since[i] = None
            continue
        if since[i] is None:
            since[i] = s.t_s
        if s.t_s - since[i] >= cfg.persist_s - 1e-9 and not failed:
            failed, at = i + 1, s.t_s
    return DetectorMemory(s.t_s, g1, (model[0], model[1], model[2], model[3]), (rx, ry),
                          tuple(since), failed, at)
