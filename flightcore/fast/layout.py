"""Index layout of the float64 arrays the compiled cascade works on (see ``flightcore.fast``).

``CP`` (controller parameters, read only), ``MEM`` (controller memory, read/write), ``TGT`` (a
position setpoint with its masks) and the estimate tuple ``EST``. Module-level ints are
compile-time constants for numba.
"""

from __future__ import annotations

import math

import numpy as np

from flightcore.config import ControllerKind
from flightcore.design import Gains
from flightcore.params import VehicleParams
from flightcore.stages import AttitudeTarget, Estimate, PositionMemory, PositionTarget

# --- CP: controller parameters (gains, config and the controller's vehicle model) -------------
CP_PAPER = 0                       # 1.0 for the paper cascade, 0.0 for default
CP_K = 1                           # 9 gains: k_x[0..2], k_y[0..2], k_z[0..2] (paper pads with 0)
CP_KP_ROLL, CP_KD_ROLL, CP_KP_PITCH, CP_KD_PITCH, CP_KP_YAW, CP_KD_YAW = 10, 11, 12, 13, 14, 15
CP_PD_TORQUE = 16
CP_TILT_MAX = 17                   # [rad]
CP_TAN_TILT = 18                   # tan(tilt_max) [-]
CP_RATE_MAX = 19                   # [rad/s]
CP_INT_MAX, CP_ERR_MAX, CP_INT_BAND, CP_TAU_MASS = 20, 21, 22, 23
CP_POS_DT = 24                     # 1 / position_hz [s]
CP_MASS, CP_G, CP_B, CP_D, CP_ARM = 25, 26, 27, 28, 29
CP_IXX, CP_IYY, CP_IZZ = 30, 31, 32
CP_LO2, CP_HI2 = 33, 34            # omega_min^2, omega_max^2 [(rad/s)^2]
CP_LIN_DRAG = 35                   # [N s/m]
CP_MAX_THRUST = 36                 # [N]
CP_TWO = 37                        # 2.0, read at run time (see kernels.pysquare)
N_CP = 38

# --- MEM: controller memory (PositionMemory, attitude target, mixer output) -------------------
M_INT = 0                          # 3: integral of position error [m s]
M_TPM, M_TPM_SET = 3, 4            # thrust-per-mass estimate [1/kg] and whether it is set
M_SAT = 5                          # PositionMemory.saturated
M_MIX_SAT = 6                      # mixer saturated since the last position step
M_Q = 7                            # 4: attitude target quaternion (w, x, y, z)
M_Q_SET = 11                       # 0.0: rates-only target (q is None)
M_RATE = 12                        # 3: body-rate feed-forward [rad/s]
M_THRUST, M_TIME = 15, 16          # [N], [s]
M_CMD = 17                         # 4: rotor speed commands [rad/s]
M_CASCADE_SAT = 21                 # the last mixer call saturated
N_MEM = 22

# --- TGT: position setpoint --------------------------------------------------------------------
T_POS, T_VEL, T_ACC, T_JERK = 0, 3, 6, 9
T_YAW, T_YAW_RATE = 12, 13
T_HAS_POS, T_HAS_VEL, T_HAS_ACC, T_HAS_YAW, T_HAS_YAW_RATE = 14, 15, 16, 17, 18
N_TGT = 19

# --- EST: the estimate as a tuple of 19 floats ---------------------------------------------
E_POS, E_VEL, E_EULER, E_RATE, E_SF, E_OMEGA = 0, 3, 6, 9, 12, 15
N_EST = 19


def pack_controller(gains: Gains, model: VehicleParams) -> np.ndarray:
    """CP array of a designed cascade on the controller's model."""
    cfg = gains.config
    cp = np.zeros(N_CP)
    cp[CP_PAPER] = 1.0 if cfg.kind is ControllerKind.PAPER else 0.0
    for axis, k in enumerate((gains.k_x, gains.k_y, gains.k_z)):
        cp[CP_K + 3 * axis:CP_K + 3 * axis + len(k)] = k
    cp[CP_KP_ROLL:CP_KD_YAW + 1] = (cfg.kp_roll, cfg.kd_roll, cfg.kp_pitch, cfg.kd_pitch,
                                    cfg.kp_yaw, cfg.kd_yaw)
    cp[CP_PD_TORQUE] = float(cfg.pd_in_torque_units)
    cp[CP_TILT_MAX] = cfg.tilt_max_rad
    cp[CP_TAN_TILT] = math.tan(cfg.tilt_max_rad)
    cp[CP_RATE_MAX] = cfg.rate_max_rad_s
    cp[CP_INT_MAX] = cfg.integral_max_m_s2
    cp[CP_ERR_MAX] = cfg.error_max_m
    cp[CP_INT_BAND] = cfg.integral_band_m
    cp[CP_TAU_MASS] = cfg.mass_adapt_tau_s
    cp[CP_POS_DT] = 1.0 / cfg.position_hz
    m = model
    cp[CP_MASS], cp[CP_G], cp[CP_B], cp[CP_D], cp[CP_ARM] = (
        m.mass_kg, m.gravity_m_s2, m.thrust_coeff_n_s2, m.drag_coeff_nm_s2, m.arm_length_m)
    cp[CP_IXX], cp[CP_IYY], cp[CP_IZZ] = m.ixx_kg_m2, m.iyy_kg_m2, m.izz_kg_m2
    cp[CP_LO2], cp[CP_HI2] = m.omega_min_rad_s ** 2, m.omega_max_rad_s ** 2
    cp[CP_LIN_DRAG] = m.linear_drag_n_s_m
    cp[CP_MAX_THRUST] = m.max_thrust_n
    cp[CP_TWO] = 2.0
    return cp


def new_memory() -> np.ndarray:
    """MEM of a fresh cascade (``Cascade.__init__``)."""
    return np.zeros(N_MEM)


def pack_target(target: PositionTarget, out: np.ndarray | None = None) -> np.ndarray:
    """TGT array of a PositionTarget (None fields become masks)."""
    t = np.zeros(N_TGT) if out is None else out
    t[:] = 0.0
    for slot, flag, value in ((T_POS, T_HAS_POS, target.pos_ned_m),
                              (T_VEL, T_HAS_VEL, target.vel_ned_m_s),
                              (T_ACC, T_HAS_ACC, target.acc_ned_m_s2)):
        if value is not None:
            t[slot:slot + 3] = value
            t[flag] = 1.0
    t[T_JERK:T_JERK + 3] = target.jerk_ned_m_s3
    if target.yaw_rad is not None:
        t[T_YAW], t[T_HAS_YAW] = target.yaw_rad, 1.0
    if target.yaw_rate_rad_s is not None:
        t[T_YAW_RATE], t[T_HAS_YAW_RATE] = target.yaw_rate_rad_s, 1.0
    return t


def est_tuple(est: Estimate) -> tuple[float, ...]:
    """The EST tuple of an Estimate."""
    return (*est.pos_ned_m, *est.vel_ned_m_s, *est.euler_rad, *est.rate_frd_rad_s,
            *est.specific_force_frd_m_s2, *est.rotor_speed_rad_s)


def memory_to_stage(mem: np.ndarray) -> tuple[PositionMemory, AttitudeTarget]:
    """The PositionMemory and AttitudeTarget held in a MEM array."""
    pm = PositionMemory((float(mem[M_INT]), float(mem[M_INT + 1]), float(mem[M_INT + 2])),
                        float(mem[M_TPM]) if mem[M_TPM_SET] else None, bool(mem[M_SAT]))
    q = tuple(float(v) for v in mem[M_Q:M_Q + 4]) if mem[M_Q_SET] else None
    att = AttitudeTarget(q, tuple(float(v) for v in mem[M_RATE:M_RATE + 3]),
                         float(mem[M_THRUST]), float(mem[M_TIME]))
    return pm, att


def set_attitude_target(mem: np.ndarray, att: AttitudeTarget) -> None:
    """Write an AttitudeTarget into MEM (``Cascade.set_attitude_target``)."""
    if att.q_ned_frd is None:
        mem[M_Q_SET] = 0.0
        mem[M_Q:M_Q + 4] = 0.0
    else:
        mem[M_Q_SET] = 1.0
        mem[M_Q:M_Q + 4] = att.q_ned_frd
    mem[M_RATE:M_RATE + 3] = att.rate_frd_rad_s
    mem[M_THRUST], mem[M_TIME] = att.thrust_n, att.time_s
