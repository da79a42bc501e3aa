"""Compiled step of the rotor-failure detector (``flightcore.faultdetect.detect_step``).

The same operations in the same order on scalars, so both give the same numbers; the memory
is flat (``None`` times as NaN). ``FastDetector`` keeps that memory and exposes
``detect_step``'s ``DetectorMemory`` on demand, so a real-time vehicle runs the detector at
the attitude rate for a few microseconds a sample instead of tens.

    pack_detector(cfg, params) -> float64[N_DP]
    detect_kernel(dp, t, gyro, cmd, prev_t, prev_gyro, prev_model, residual, since)
        -> (model, residual, since, failed, detected_at)
"""

from __future__ import annotations

import math

import numpy as np

from flightcore.estimator.measurements import ImuSample
from flightcore.fast import njit
from flightcore.faultdetect import DetectorConfig, DetectorMemory
from flightcore.params import VehicleParams

NAN = math.nan
(DP_TAU_UP, DP_TAU_DN, DP_WMIN, DP_WMAX, DP_B, DP_ARM, DP_IX, DP_IY, DP_IZ, DP_IR, DP_MASS,
 DP_G, DP_FILTER_TAU, DP_RATIO, DP_CROSS, DP_PERSIST, DP_MIN_THRUST, DP_MODEL_ERR,
 DP_MIN_TORQUE) = range(19)
N_DP = 19


def pack_detector(cfg: DetectorConfig, params: VehicleParams) -> np.ndarray:
    """The detector's thresholds and the vehicle's model as one float64 array [SI units]."""
    P = params
    return np.array([P.motor_tau_up_s, P.motor_tau_down_s, P.omega_min_rad_s, P.omega_max_rad_s,
                     P.thrust_coeff_n_s2, P.arm_length_m, P.ixx_kg_m2, P.iyy_kg_m2, P.izz_kg_m2,
                     P.rotor_inertia_kg_m2, P.mass_kg, P.gravity_m_s2, cfg.filter_tau_s,
                     cfg.ratio, cfg.cross_ratio, cfg.persist_s, cfg.min_thrust_ratio,
                     cfg.model_error_ratio, cfg.min_torque_nm], dtype=np.float64)


@njit
def detect_kernel(dp, t, gyro, cmd, prev_t, prev_gyro, prev_model, residual, since):
    """One sample at ``t`` [s] (gyro FRD [rad/s], rotor commands [rad/s]) after the previous
    one at ``prev_t``; ``since`` holds NaN for "not hit". Returns the rotor model, the filtered
    residual (tau_x, tau_y) [N m], ``since``, the rotor declared failed (0: none) and when."""
    dt = t - prev_t
    a_up = math.exp(-dt / dp[DP_TAU_UP])
    a_dn = math.exp(-dt / dp[DP_TAU_DN])
    lo, hi = dp[DP_WMIN], dp[DP_WMAX]
    m = [0.0, 0.0, 0.0, 0.0]
    for i in range(4):
        c = min(max(cmd[i], lo), hi)
        w = prev_model[i]
        m[i] = c + (w - c) * (a_up if c > w else a_dn)
    b, arm = dp[DP_B], dp[DP_ARM]
    f0, f1, f2, f3 = b * m[0] * m[0], b * m[1] * m[1], b * m[2] * m[2], b * m[3] * m[3]
    tau_x_model, tau_y_model = arm * (f3 - f1), arm * (f2 - f0)
    g0, g1 = prev_gyro, gyro
    p, q, r = 0.5 * (g0[0] + g1[0]), 0.5 * (g0[1] + g1[1]), 0.5 * (g0[2] + g1[2])
    ix, iy, iz = dp[DP_IX], dp[DP_IY], dp[DP_IZ]
    big_omega = -m[0] + m[1] - m[2] + m[3]
    ir = dp[DP_IR]
    tau_x_meas = ix * (g1[0] - g0[0]) / dt - (q * r * (iy - iz) + ir * q * big_omega)
    tau_y_meas = iy * (g1[1] - g0[1]) / dt - (p * r * (iz - ix) - ir * p * big_omega)
    a = min(1.0, dt / dp[DP_FILTER_TAU])
    rx = residual[0] + a * ((tau_x_meas - tau_x_model) - residual[0])
    ry = residual[1] + a * ((tau_y_meas - tau_y_model) - residual[1])
    active = f0 + f1 + f2 + f3 > dp[DP_MIN_THRUST] * dp[DP_MASS] * dp[DP_G]
    slack = dp[DP_MODEL_ERR] * math.hypot(tau_x_model, tau_y_model)
    fs = (f0, f1, f2, f3)
    xs = (-arm, 0.0, arm, 0.0)
    ys = (0.0, arm, 0.0, -arm)
    out = [since[0], since[1], since[2], since[3]]
    failed, at = 0, NAN
    for i in range(4):
        size = fs[i] * arm
        along = (rx * ys[i] - ry * xs[i]) / arm
        across = (rx * xs[i] + ry * ys[i]) / arm
        hit = active and along > max(dp[DP_RATIO] * size, dp[DP_MIN_TORQUE]) + slack and \
            abs(across) < dp[DP_CROSS] * size + slack
        if not hit:
            out[i] = NAN
            continue
        if math.isnan(out[i]):
            out[i] = t
        if t - out[i] >= dp[DP_PERSIST] - 1e-9 and failed == 0:
            failed, at = i + 1, t
    return ((m[0], m[1], m[2], m[3]), (rx, ry), (out[0], out[1], out[2], out[3]), failed, at)


def _nan(x: float | None) -> float:
    return NAN if x is None else x


def _none(x: float) -> float | None:
    return None if x != x else x


class FastDetector:
    """``detect_step`` with its memory kept flat for the compiled kernel.

    Parameters
    ----------
    config : DetectorConfig
        Thresholds.
    params : VehicleParams
        The vehicle's model of itself.
    """

    def __init__(self, config: DetectorConfig, params: VehicleParams) -> None:
        self.dp = pack_detector(config, params)
        warm()
        self.reset()

    def reset(self) -> None:
        self.t_s = NAN
        self.gyro: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self.model: tuple[float, ...] | None = None
        self.residual = (0.0, 0.0)
        self.since = (NAN, NAN, NAN, NAN)
        self.failed = 0
        self.detected_at_s: float | None = None

    def step(self, s: ImuSample, rotor_cmd_rad_s: tuple[float, float, float, float]) -> int:
        """One sample (as ``detect_step``); returns the rotor declared failed (0: none)."""
        if self.failed:
            return self.failed
        c, g = rotor_cmd_rad_s, s.gyro_frd_rad_s         # floats: one compiled signature
        cmd = (float(c[0]), float(c[1]), float(c[2]), float(c[3]))
        gyro = (float(g[0]), float(g[1]), float(g[2]))
        if self.t_s != self.t_s:                         # the first sample: remember it
            self.t_s, self.gyro, self.model = s.t_s, gyro, cmd   # type: ignore[assignment]
            return 0
        if s.t_s - self.t_s <= 0.0:
            return 0
        model, self.residual, self.since, failed, at = detect_kernel(
            self.dp, float(s.t_s), gyro, cmd, float(self.t_s), self.gyro, self.model or cmd,
            self.residual, self.since)
        self.t_s, self.gyro, self.model = s.t_s, gyro, model   # type: ignore[assignment]
        self.failed, self.detected_at_s = failed, _none(at)
        return failed

    @property
    def memory(self) -> DetectorMemory:
        """The memory as ``detect_step`` keeps it."""
        return DetectorMemory(_none(self.t_s), self.gyro,
                              None if self.model is None else tuple(self.model),  # type: ignore[arg-type]
                              self.residual, tuple(_none(x) for x in self.since), self.failed,
                              self.detected_at_s)


_WARM: list[bool] = []


def warm() -> None:
    """Compile (first-ever run) or load from the disk cache the kernel, once per process."""
    if _WARM:
        return
    from flightcore.fast import announce_compile
    announce_compile("rotor-failure detector", detect_kernel)
    z3, z4 = (0.0, 0.0, 0.0), (400.0, 400.0, 400.0, 400.0)
    dp = np.ones(N_DP)
    detect_kernel(dp, 0.002, z3, z4, 0.0, z3, z4, (0.0, 0.0), (NAN, NAN, NAN, NAN))
    _WARM.append(True)
