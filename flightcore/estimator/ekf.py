"""The error-state Kalman filter: covariance prediction and scalar sequential fusion (numpy).

Error state (15): 0-2 position NED [m], 3-5 velocity NED [m/s], 6-8 attitude error as a rotation
vector in NED [rad], 9-11 gyro bias FRD [rad/s], 12-14 accelerometer bias FRD [m/s^2].
Linearised error dynamics (world-frame attitude error):

    dp' = dv,   dv' = -[R f]x dtheta - R dba,   dtheta' = -R dbg,   dbg' = w_bg,   dba' = w_ba

Runs at the filter rate (~100 Hz) on 15x15 arrays; the nominal state runs at the IMU rate in
``nav`` over plain floats.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from flightcore.estimator.nav import NavState, inject, quat_to_dcm
from flightcore.estimator.params import EstimatorParams
from flightcore.frames import Vec3

N = 15
POS, VEL, ATT, BG, BA = slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12), slice(12, 15)


class Innovation(NamedTuple):
    """One fused (or rejected) measurement: innovations, their variances and test ratios.

    ``test_ratio = innovation^2 / (gate^2 * innovation_variance)`` per axis, as PX4 EKF2's
    ``setEstimatorAidStatusTestRatio``; any axis > 1 rejects the whole measurement.
    """

    innovation: tuple[float, ...]
    variance: tuple[float, ...]
    test_ratio: tuple[float, ...]
    fused: bool


class FusionResult(NamedTuple):
    nav: NavState
    P: np.ndarray
    report: Innovation


def initial_covariance(params: EstimatorParams) -> np.ndarray:
    """Diagonal initial covariance from the 1-sigma values in ``params``."""
    p = params
    sig = ([p.init_pos_m] * 3 + [p.init_vel_m_s] * 3 + [p.init_att_rad] * 3
           + [p.init_gyro_bias_rad_s] * 3 + [p.init_accel_bias_m_s2] * 3)
    return np.diag(np.square(sig))


def process_noise(params: EstimatorParams, dt: float) -> np.ndarray:
    """Discrete process noise over ``dt`` [s] (isotropic densities, so frame-free)."""
    p = params
    q = np.zeros(N)
    q[VEL] = p.accel_noise_m_s2_rthz ** 2 * dt
    q[ATT] = p.gyro_noise_rad_s_rthz ** 2 * dt
    q[BG] = p.gyro_bias_rw_rad_s2_rthz ** 2 * dt
    q[BA] = p.accel_bias_rw_m_s3_rthz ** 2 * dt
    return np.diag(q)


def transition(nav: NavState, f_frd_m_s2: Vec3, dt: float) -> np.ndarray:
    """First-order error-state transition matrix I + F dt over ``dt`` [s]."""
    R = np.array(quat_to_dcm(nav.q_ned_frd)).reshape(3, 3)
    fn = R @ np.asarray(f_frd_m_s2)
    Phi = np.eye(N)
    Phi[POS, VEL] = np.eye(3) * dt
    Phi[VEL, ATT] = -skew(fn) * dt
    Phi[VEL, BA] = -R * dt
    Phi[ATT, BG] = -R * dt
    return Phi


def predict_covariance(P: np.ndarray, nav: NavState, f_frd_m_s2: Vec3, dt: float,
                       params: EstimatorParams) -> np.ndarray:
    """P(k+1) = Phi P Phi^T + Q for the mean bias-corrected specific force over ``dt``."""
    Phi = transition(nav, f_frd_m_s2, dt)
    P = Phi @ P @ Phi.T + process_noise(params, dt)
    return 0.5 * (P + P.T)


def fuse(nav: NavState, P: np.ndarray, y: tuple[float, ...], H: np.ndarray,
         r: tuple[float, ...], gate: float) -> FusionResult:
    """Fuse innovations ``y`` (rows of ``H``, noise variances ``r``) one axis at a time.

    The whole measurement is rejected when any axis fails its gate (EKF2 behaviour); the
    correction is injected into the nominal state once, after the last axis.
    """
    S = np.einsum("ij,jk,ik->i", H, P, H) + np.asarray(r)
    ratios = tuple(float(yi * yi / (gate * gate * si)) for yi, si in zip(y, S, strict=True))
    if not all(math.isfinite(v) for v in ratios) or max(ratios) > 1.0:
        return FusionResult(nav, P, Innovation(tuple(y), tuple(S.tolist()), ratios, False))
    dx = np.zeros(N)
    for i, ri in enumerate(r):
        h = H[i]
        Ph = P @ h
        s = float(h @ Ph) + ri
        k = Ph / s
        dx += k * (y[i] - float(h @ dx))
        P = P - np.outer(k, Ph)
    P = 0.5 * (P + P.T)
    return FusionResult(inject(nav, tuple(dx.tolist())), P,
                        Innovation(tuple(y), tuple(S.tolist()), ratios, True))


def yaw_row(nav: NavState) -> tuple[float, np.ndarray]:
    """ZYX yaw [rad] of the nominal attitude and its derivative w.r.t. the attitude error."""
    R = quat_to_dcm(nav.q_ned_frd)
    c = R[0] * R[0] + R[3] * R[3]
    h = np.zeros(N)
    h[6] = -R[0] * R[6] / c
    h[7] = -R[3] * R[6] / c
    h[8] = 1.0
    return math.atan2(R[3], R[0]), h


def rows(block: slice, axes: tuple[int, ...] = (0, 1, 2)) -> np.ndarray:
    """Selection rows of H for components ``axes`` of the error-state ``block``."""
    H = np.zeros((len(axes), N))
    for i, a in enumerate(axes):
        H[i, block.start + a] = 1.0
    return H


def skew(v: np.ndarray) -> np.ndarray:
    """The cross-product matrix [v]x."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
