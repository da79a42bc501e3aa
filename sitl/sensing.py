"""Sense -> estimate for one simulated vehicle: the sensor rig feeding the estimator.

    sensing.tick(t, x, omega, sf)     every plant tick (IMU rate), truth in
    sensing.estimate(omega)           -> flightcore.stages.Estimate for the cascade

Also keeps an estimation log against the truth (position/velocity error, NEES of the filter at
its fusion horizon) for ``metrics()``. The ideal suite needs none of this: the runner reads the
true state then.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, fields, replace

import numpy as np

from flightcore.errors import ConfigError
from flightcore.estimator import Estimator, EstimatorParams, EstimatorStatus, NavState
from flightcore.frames import euler_to_quat, quat_to_euler
from flightcore.params import VehicleParams
from flightcore.stages import Estimate
from sitl.dynamics import State
from sitl.sensors.models import earth_field_ned_gauss
from sitl.sensors.params import SensorSuite
from sitl.sensors.rig import SensorRig, max_latency_s

EST_COLUMNS = ("t", "x_est", "y_est", "z_est", "vx_est", "vy_est", "vz_est", "roll_est",
               "pitch_est", "yaw_est", "pos_err", "vel_err", "att_err", "nees", "pos_valid")
LOG_EVERY_S = 0.01
NEES_DOF = 6


def estimator_params(suite: SensorSuite, vehicle: VehicleParams) -> EstimatorParams:
    """Estimator tuning from the suite's sensor specs, then its ``[estimator]`` overrides."""
    base = EstimatorParams(gravity_m_s2=vehicle.gravity_m_s2, delay_s=max_latency_s(suite),
                           origin_lla=suite.home.lla())
    imu = suite.imu
    if imu is not None:
        # Floors keep the filter honest about what the IMU model adds beyond white noise.
        base = replace(base, gyro_noise_rad_s_rthz=max(imu.gyro_noise_rad_s_rthz, 1e-5),
                       accel_noise_m_s2_rthz=max(imu.accel_noise_m_s2_rthz, 1e-4),
                       gyro_bias_rw_rad_s2_rthz=max(imu.gyro_bias_rw_rad_s2_rthz, 1e-6),
                       accel_bias_rw_m_s3_rthz=max(imu.accel_bias_rw_m_s3_rthz, 1e-5),
                       init_gyro_bias_rad_s=max(3.0 * imu.gyro_turn_on_bias_rad_s, 1e-3),
                       init_accel_bias_m_s2=max(imu.accel_turn_on_bias_m_s2, 1e-2))
    if suite.mag is not None:                 # the field at home is known (EKF2: WMM tables)
        base = replace(base, mag_field_ned_gauss=earth_field_ned_gauss(suite.mag),
                       mag_noise_gauss=max(suite.mag.noise_gauss),
                       mag_declination_rad=math.radians(suite.mag.declination_deg))
    known = {f.name for f in fields(EstimatorParams)}
    over = dict(suite.estimator)
    bad = sorted(set(over) - known)
    if bad:
        raise ConfigError(f"[estimator] unknown key(s): {', '.join(bad)}")
    for key in ("origin_lla", "mag_field_ned_gauss"):
        if isinstance(over.get(key), list | tuple):
            over[key] = tuple(over[key])
    try:
        return replace(base, **over)
    except TypeError as exc:
        raise ConfigError(f"[estimator] {exc}") from None


@dataclass(frozen=True, slots=True)
class EstimationMetrics:
    """How well the estimator did against the truth (t >= metrics_from_s).

    NEES of the filter's position+velocity (6 dof) at its fusion horizon: its mean, the 95 %
    two-sided chi-square bounds for the mean of samples taken 1 s apart (about independent),
    and the fraction of all samples inside the per-sample 95 % bounds.
    """

    suite: str
    pos_rmse_m: float
    pos_max_m: float
    vel_rmse_m_s: float
    att_rmse_deg: float
    nees_mean: float
    nees_bounds: tuple[float, float]
    nees_in_bounds: float
    pos_valid_frac: float

    @property
    def consistent(self) -> bool:
        return self.nees_bounds[0] <= self.nees_mean <= self.nees_bounds[1]

    def to_json(self) -> dict[str, object]:
        return {"suite": self.suite, "pos_rmse_m": self.pos_rmse_m, "pos_max_m": self.pos_max_m,
                "vel_rmse_m_s": self.vel_rmse_m_s, "att_rmse_deg": self.att_rmse_deg,
                "nees_mean": self.nees_mean, "nees_bounds": list(self.nees_bounds),
                "nees_in_bounds": self.nees_in_bounds, "nees_consistent": self.consistent,
                "pos_valid_frac": self.pos_valid_frac}


class Sensing:
    """The sensor rig and the estimator of one simulated vehicle.

    Parameters
    ----------
    suite : SensorSuite
        Not ideal.
    vehicle : VehicleParams
        The plant's parameters (gravity, hover rotor speed).
    plant_hz : int
        Plant rate [Hz].
    x0 : State
        Initial true state; the estimator starts from it (the vehicle knows where it was armed).
    seed : int
        The run's seed (the suite's own seed wins when it has one).
    """

    def __init__(self, suite: SensorSuite, vehicle: VehicleParams, plant_hz: int, x0: State,
                 seed: int, *, nav0: NavState | None = None) -> None:
        self.suite = suite
        self.rig = SensorRig(suite, plant_hz, vehicle.hover_omega_rad_s, seed)
        self.params = estimator_params(suite, vehicle)
        nav = nav0 or NavState((x0[0], x0[2], x0[4]), (x0[1], x0[3], x0[5]),
                               euler_to_quat(x0[6], x0[8], x0[10]))
        self.estimator = Estimator(self.params, nav, 0.0)
        self._truth: deque[tuple[float, State]] = deque()
        self._log_every = max(1, round(LOG_EVERY_S * plant_hz))
        self._k = 0
        self._rows: list[tuple[float, ...]] = []

    def tick(self, t: float, x: State, omega: tuple[float, ...],
             sf: tuple[float, float, float],
             rate_frd: tuple[float, float, float] | None = None) -> None:
        """Sample the sensors at ``t`` and feed the estimator (measurements before the IMU)."""
        imu, delivered = self.rig.tick(t, x, omega, sf, rate_frd)
        est = self.estimator
        for m in delivered:
            est.measure(m)
        if imu is not None:
            est.imu(imu)
        self._truth.append((t, x))
        while self._truth and self._truth[0][0] < est.core_t - 1e-9:
            self._truth.popleft()
        if self._k % self._log_every == 0:
            self._log(t, x)
        self._k += 1

    def estimate(self, omega: tuple[float, float, float, float]) -> Estimate:
        """What the cascade flies on: the estimator's output, rates and bias-corrected accel."""
        est = self.estimator
        nav = est.nav()
        imu = self.rig.last_imu
        ba = nav.accel_bias_frd_m_s2
        acc = (0.0, 0.0, 0.0) if imu is None else (imu.accel_frd_m_s2[0] - ba[0],
                                                   imu.accel_frd_m_s2[1] - ba[1],
                                                   imu.accel_frd_m_s2[2] - ba[2])
        return Estimate(nav.pos_ned_m, nav.vel_ned_m_s, quat_to_euler(nav.q_ned_frd),
                        est.rate_frd_rad_s(), acc, omega)

    def status(self) -> EstimatorStatus:
        return self.estimator.status()

    # ---- evaluation against the truth --------------------------------------------------------
    def _log(self, t: float, x: State) -> None:
        est = self.estimator
        nav = est.nav()
        p, v = nav.pos_ned_m, nav.vel_ned_m_s
        e = quat_to_euler(nav.q_ned_frd)
        pe = math.dist(p, (x[0], x[2], x[4]))
        ve = math.dist(v, (x[1], x[3], x[5]))
        qt = euler_to_quat(x[6], x[8], x[10])
        dot = abs(sum(a * b for a, b in zip(qt, nav.q_ned_frd, strict=True)))
        ae = math.degrees(2.0 * math.acos(min(1.0, dot)))
        nees = math.nan
        if self._truth:
            tc, xc = self._truth[0]
            if abs(tc - est.core_t) < 1e-6:
                c = est.core
                err = np.array([xc[0] - c.pos_ned_m[0], xc[2] - c.pos_ned_m[1],
                                xc[4] - c.pos_ned_m[2], xc[1] - c.vel_ned_m_s[0],
                                xc[3] - c.vel_ned_m_s[1], xc[5] - c.vel_ned_m_s[2]])
                nees = float(err @ np.linalg.solve(est.P[:6, :6], err))
        self._rows.append((t, *p, *v, *e, pe, ve, ae, nees, float(est.status().pos_valid)))

    def log(self) -> np.ndarray:
        return np.array(self._rows, dtype=float).reshape(-1, len(EST_COLUMNS))

    def metrics(self, metrics_from_s: float) -> EstimationMetrics:
        return estimation_metrics(self.suite.name, self.log(), metrics_from_s)


def estimation_metrics(suite: str, log: np.ndarray, metrics_from_s: float,
                       ) -> EstimationMetrics:
    """EstimationMetrics of an estimation log (``EST_COLUMNS``) over t >= metrics_from_s."""
    from scipy.special import gammaincinv

    def chi2_ppf(q: float, dof: int) -> float:
        return 2.0 * float(gammaincinv(0.5 * dof, q))

    nan = math.nan
    sel = log[:, 0] >= metrics_from_s
    if not sel.any():
        return EstimationMetrics(suite, nan, nan, nan, nan, nan, (nan, nan), nan, nan)
    L = log[sel]
    nees = L[:, 13][np.isfinite(L[:, 13])]
    per_s = max(1, round(1.0 / LOG_EVERY_S))
    sub = nees[::per_s]
    n = max(1, sub.size)
    lo, hi = chi2_ppf(0.025, NEES_DOF * n) / n, chi2_ppf(0.975, NEES_DOF * n) / n
    plo, phi = chi2_ppf(0.025, NEES_DOF), chi2_ppf(0.975, NEES_DOF)
    inside = float(np.mean((nees >= plo) & (nees <= phi))) if nees.size else nan
    return EstimationMetrics(
        suite, float(np.sqrt(np.mean(L[:, 10] ** 2))), float(L[:, 10].max()),
        float(np.sqrt(np.mean(L[:, 11] ** 2))), float(np.sqrt(np.mean(L[:, 12] ** 2))),
        float(sub.mean()) if sub.size else nan, (float(lo), float(hi)), inside,
        float(L[:, 14].mean()))
