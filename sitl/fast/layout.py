"""Index layout of the per-vehicle float64 arrays of the compiled plant and loop.

``PP`` plant parameters, ``SP`` scenario parameters, ``VS`` vehicle state, ``ACC`` metric
accumulators, ``PROF`` disturbance profiles, ``FAIL`` rotor failures, ``PULSE`` pulse windows and
their accumulators, the reference table rows (a ``flightcore.fast.layout`` TGT row per position
tick) and the log rows (``sitl.runner.LOG_COLUMNS``).
"""

from __future__ import annotations

import math

import numpy as np

from flightcore.params import VehicleParams
from sitl.motors import _decay
from sitl.plant import SafetyLimits

# --- PP: plant parameters ------------------------------------------------------------------
PP_B, PP_D, PP_IR, PP_ARM, PP_M, PP_C, PP_G = 0, 1, 2, 3, 4, 5, 6
PP_IXX, PP_IYY, PP_IZZ = 7, 8, 9
PP_LO, PP_HI = 10, 11                  # rotor speed limits [rad/s]
PP_H_UP, PP_H_DOWN = 12, 13            # motor decay over half a step [-]
PP_DT = 14                             # plant step [s]
PP_COS_MAX_TILT, PP_COS_CRASH_TILT, PP_CRASH_SPEED = 15, 16, 17
PP_TWO = 18                            # 2.0, read at run time (flightcore.fast.kernels.pysquare)
PP_GAMMA = 19                          # yaw damping [N m s/rad]
N_PP = 20

# --- VS: vehicle state ---------------------------------------------------------------------
VS_X = 0                               # 12: rigid-body state (sitl.dynamics)
VS_OMEGA = 12                          # 4: rotor speeds [rad/s]
VS_W = 16                              # 13: exogenous input held over the next step
VS_GUST = 29                           # 3: turbulence state [m/s]
VS_LANDED = 32
VS_STATUS = 33                         # ExitStatus code (STATUS_CODES)
VS_K = 34                              # next plant tick to run
VS_SAT_TICKS = 35                      # attitude ticks with a saturated mixer
VS_DONE = 36
VS_K_END = 37                          # last tick run (sim time = (k_end + 1) dt)
N_VS = 38

# ExitStatus codes: the order of sitl.plant.ExitStatus
ST_OK, ST_NAN, ST_OVER_TILT, ST_FLY_AWAY, ST_GROUND_CRASH = 0, 1, 2, 3, 4

# --- SP: scenario parameters ---------------------------------------------------------------
SP_N_STEPS, SP_POS_EVERY, SP_ATT_EVERY = 0, 1, 2
SP_DISTURBED, SP_TURB = 3, 4           # flags
SP_WIND = 5                            # 3: mean wind NED [m/s]
SP_WIND_A, SP_WIND_S = 8, 9            # gust decay per step and noise scale [m/s]
SP_MAX_ERROR = 10                      # fly-away distance [m]
SP_METRICS_FROM = 11                   # [s]
SP_REF_ROW = 12                        # first row of this vehicle's reference table
SP_N_PROF, SP_N_FAIL, SP_N_PULSE = 13, 14, 15
SP_NOISE_ROW = 16                      # row in the noise array (turbulent vehicles)
N_SP = 17

# --- PROF rows: one disturbance profile ----------------------------------------------------
PR_SLOT, PR_SHAPE, PR_START, PR_MAG, PR_DUR = 0, 1, 2, 3, 4   # slot: index into w (0..5)
N_PR = 5
SHAPE_PULSE, SHAPE_STEP, SHAPE_RAMP = 0, 1, 2

# --- FAIL rows: rotor failure ----------------------------------------------------------------
FA_ROTOR, FA_T = 0, 1                  # rotor index 0..3, time [s]
N_FA = 2

# --- PULSE rows: window and accumulators of one force/torque pulse -------------------------
PU_START, PU_END = 0, 1                # window [start, end) [s]
PU_PEAK, PU_N, PU_LAST_ABOVE = 2, 3, 4  # peak error [m], rows in window, last t with err >= 1 cm
N_PU = 5
RECOVERY_BAND_M = 0.01

# --- ACC: metric accumulators --------------------------------------------------------------
AC_SUMSQ_SEL, AC_N_SEL, AC_MAX_SEL = 0, 1, 2
AC_SUMSQ_ALL, AC_N_ALL, AC_MAX_TILT = 3, 4, 5
N_AC = 6

N_LOG = 26                             # len(sitl.runner.LOG_COLUMNS)


def pack_plant(params: VehicleParams, dt: float, limits: SafetyLimits) -> np.ndarray:
    """PP array of the plant's parameters at step ``dt`` [s] (constants as ``sitl.plant``)."""
    P = params
    pp = np.zeros(N_PP)
    pp[PP_B], pp[PP_D], pp[PP_IR], pp[PP_ARM] = (P.thrust_coeff_n_s2, P.drag_coeff_nm_s2,
                                                 P.rotor_inertia_kg_m2, P.arm_length_m)
    pp[PP_M], pp[PP_C], pp[PP_G] = P.mass_kg, P.linear_drag_n_s_m, P.gravity_m_s2
    pp[PP_IXX], pp[PP_IYY], pp[PP_IZZ] = P.ixx_kg_m2, P.iyy_kg_m2, P.izz_kg_m2
    pp[PP_LO], pp[PP_HI] = P.omega_min_rad_s, P.omega_max_rad_s
    pp[PP_H_UP], pp[PP_H_DOWN] = _decay(P.motor_tau_up_s, P.motor_tau_down_s, 0.5 * dt)
    pp[PP_DT] = dt
    pp[PP_COS_MAX_TILT] = math.cos(math.radians(limits.max_tilt_deg))
    pp[PP_COS_CRASH_TILT] = math.cos(math.radians(limits.crash_tilt_deg))
    pp[PP_CRASH_SPEED] = limits.crash_speed_m_s
    pp[PP_TWO] = 2.0
    pp[PP_GAMMA] = P.yaw_damping_nm_s_rad
    return pp
