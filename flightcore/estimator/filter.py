"""The estimator shell: a delayed fusion horizon and an output predictor, like PX4 EKF2.

On each IMU sample:
  1. the output predictor advances the current state with the sample (1 kHz, plain floats);
  2. the sample is queued; the core filter consumes samples older than ``delay_s`` (the fusion
     horizon), predicts its covariance at ``filter_hz`` and fuses every queued measurement whose
     time of validity it has reached, so a GPS fix 150 ms late is fused where it was measured;
  3. the output predictor is pulled towards the core by comparing the core with the output's own
     past state at the horizon (EKF2 ``calculateOutputStates``): time constants ``tau_*``.
With ``delay_s = 0`` the output is the core state itself.
"""

from __future__ import annotations

import heapq
import itertools
import math
from collections import deque
from typing import NamedTuple

import numpy as np

from flightcore.estimator import ekf
from flightcore.estimator.geo import altitude_from_pressure, lla_to_ned
from flightcore.estimator.measurements import BaroSample, GpsFix, ImuSample, MagSample, MocapPose
from flightcore.estimator.nav import (
    NavState,
    qconj,
    qmul,
    qnormalize,
    quat_to_dcm,
    quat_to_rotvec,
    rotate,
    rotate_inverse,
    rotvec_to_quat,
    strapdown,
)
from flightcore.estimator.params import EstimatorParams
from flightcore.frames import Vec3, wrap_pi

Measurement = GpsFix | BaroSample | MagSample | MocapPose
NO_INNOVATION = ekf.Innovation((), (), (), False)


class EstimatorStatus(NamedTuple):
    """What the estimator reports (PX4 ESTIMATOR_STATUS / estimator_status_flags).

    ``pos_valid`` is False once horizontal position has had no aiding (GPS or mocap) for longer
    than ``noaid_timeout_s`` (EKF2_NOAID_TOUT): the condition the failsafe acts on.
    """

    t_s: float                          # time of the core (fusion horizon)
    pos_valid: bool
    hgt_valid: bool
    dead_reckoning_s: float             # time since the last horizontal position aiding
    cov_diag: tuple[float, ...]         # 15 error-state variances
    gps_pos: ekf.Innovation
    gps_vel: ekf.Innovation
    baro_hgt: ekf.Innovation
    mag: ekf.Innovation                 # 3-axis field, or the heading alone
    mocap_pos: ekf.Innovation
    mocap_att: ekf.Innovation
    fused: int
    rejected: int
    late: int                           # measurements older than the horizon (fused at once)
    yaw_resets: int = 0                 # heading reset to the magnetometer after rejections
    pos_resets: int = 0                 # position reset to GPS / mocap after rejections


class _Queued(NamedTuple):
    imu: ImuSample
    dt: float
    out: NavState                      # output predictor after this sample
    corr: tuple[float, ...]            # cumulative output corrections when it was stored


class Estimator:
    """Error-state Kalman filter with IMU strapdown, GPS/baro/mag or mocap aiding.

    Parameters
    ----------
    params : EstimatorParams
        Noise, gates and timing.
    nav0 : NavState
        Initial nominal state (need not be right: the covariance says how wrong it may be).
    t0_s : float
        Time of ``nav0`` [s].
    """

    def __init__(self, params: EstimatorParams, nav0: NavState, t0_s: float = 0.0) -> None:
        self.params = params
        self.core = nav0
        self.P = ekf.initial_covariance(params)
        self.out = nav0
        self.core_t = t0_s
        self._last_imu_t = t0_s
        self._gyro = (0.0, 0.0, 0.0)
        self._queue: deque[_Queued] = deque()
        self._meas: list[tuple[float, int, Measurement]] = []
        self._seq = itertools.count()
        self._corr = (0.0,) * 9
        self._f_sum = [0.0, 0.0, 0.0]
        self._dt_sum = 0.0
        self._last_aid_t = t0_s
        self._last_hgt_t = t0_s
        self._reports = dict.fromkeys(("gps_pos", "gps_vel", "baro_hgt", "mag", "mocap_pos",
                                       "mocap_att"), NO_INNOVATION)
        self._fused = self._rejected = self._late = 0
        self._mag_rejected_since: float | None = None
        self._yaw_resets = 0
        self._pos_resets = 0

    # ---- inputs -------------------------------------------------------------------------
    def imu(self, s: ImuSample) -> None:
        """Advance with one IMU sample (the estimator's clock)."""
        dt = s.t_s - self._last_imu_t
        if not dt > 0.0:
            return
        self._last_imu_t = s.t_s
        self._gyro = s.gyro_frd_rad_s
        if self.params.delay_s <= 0.0:              # no horizon: the output is the core
            self._core_step(_Queued(s, dt, self.out, self._corr))
            return
        core = self.core
        self.out = strapdown(self.out._replace(gyro_bias_frd_rad_s=core.gyro_bias_frd_rad_s,
                                               accel_bias_frd_m_s2=core.accel_bias_frd_m_s2),
                             s.gyro_frd_rad_s, s.accel_frd_m_s2, dt, self.params.gravity_m_s2)
        self._queue.append(_Queued(s, dt, self.out, self._corr))
        horizon = s.t_s - self.params.delay_s + 1e-9
        while self._queue and self._queue[0].imu.t_s <= horizon:
            self._core_step(self._queue.popleft())

    def measure(self, m: Measurement) -> None:
        """Queue a measurement stamped with its time of validity."""
        if m.t_s <= self.core_t:
            self._late += m.t_s < self.core_t - 1e-6
            self._fuse(m)
        else:
            heapq.heappush(self._meas, (m.t_s, next(self._seq), m))

    # ---- outputs ------------------------------------------------------------------------
    def nav(self) -> NavState:
        """The current (output-predictor) navigation state."""
        return self.out

    def rate_frd_rad_s(self) -> Vec3:
        """Bias-corrected body rates of the newest IMU sample [rad/s]."""
        b = self.core.gyro_bias_frd_rad_s
        return (self._gyro[0] - b[0], self._gyro[1] - b[1], self._gyro[2] - b[2])

    def status(self) -> EstimatorStatus:
        p = self.params
        dr = self.core_t - self._last_aid_t
        r = self._reports
        return EstimatorStatus(
            self.core_t, dr <= p.noaid_timeout_s, self.core_t - self._last_hgt_t
            <= p.noaid_timeout_s, dr, tuple(np.diag(self.P).tolist()), r["gps_pos"],
            r["gps_vel"], r["baro_hgt"], r["mag"], r["mocap_pos"], r["mocap_att"],
            self._fused, self._rejected, self._late, self._yaw_resets, self._pos_resets)

    # ---- the core at the fusion horizon ---------------------------------------------------
    def _core_step(self, e: _Queued) -> None:
        p = self.params
        s = e.imu
        self.core = strapdown(self.core, s.gyro_frd_rad_s, s.accel_frd_m_s2, e.dt, p.gravity_m_s2)
        self.core_t = s.t_s
        ba = self.core.accel_bias_frd_m_s2
        f = self._f_sum
        f[0] += (s.accel_frd_m_s2[0] - ba[0]) * e.dt
        f[1] += (s.accel_frd_m_s2[1] - ba[1]) * e.dt
        f[2] += (s.accel_frd_m_s2[2] - ba[2]) * e.dt
        self._dt_sum += e.dt
        T = self._dt_sum
        update = self._dt_sum * p.filter_hz >= 1.0 - 1e-6
        if update:
            self.P = ekf.predict_covariance(self.P, self.core, (f[0] / T, f[1] / T, f[2] / T),
                                            T, p)
            self._f_sum = [0.0, 0.0, 0.0]
            self._dt_sum = 0.0
        while self._meas and self._meas[0][0] <= self.core_t + 1e-9:
            self._fuse(heapq.heappop(self._meas)[2])
        if p.delay_s <= 0.0:
            self.out = self.core
        elif update:                # EKF2 corrects its output once per filter update
            self._correct_output(e, T)

    def _correct_output(self, e: _Queued, dt: float) -> None:
        """Pull the output predictor towards the core (EKF2 calculateOutputStates)."""
        p = self.params
        c, o, c0 = self._corr, e.out, e.corr
        core = self.core
        ea = quat_to_rotvec(qmul(core.q_ned_frd, qconj(o.q_ned_frd)))
        ev = core.vel_ned_m_s
        ep = core.pos_ned_m
        ka = min(1.0, 0.5 * dt / p.delay_s)
        kv = min(1.0, dt / p.tau_vel_s)
        kp = min(1.0, dt / p.tau_pos_s)
        d = [0.0] * 9
        for i in range(3):
            d[i] = ka * (ea[i] - (c[i] - c0[i]))
            d[3 + i] = kv * (ev[i] - o.vel_ned_m_s[i] - (c[3 + i] - c0[3 + i]))
            d[6 + i] = kp * (ep[i] - o.pos_ned_m[i] - (c[6 + i] - c0[6 + i]))
        out = self.out
        q = qnormalize(qmul(rotvec_to_quat((d[0], d[1], d[2])), out.q_ned_frd))
        v, pp = out.vel_ned_m_s, out.pos_ned_m
        self.out = out._replace(q_ned_frd=q, vel_ned_m_s=(v[0] + d[3], v[1] + d[4], v[2] + d[5]),
                                pos_ned_m=(pp[0] + d[6], pp[1] + d[7], pp[2] + d[8]))
        self._corr = tuple(a + b for a, b in zip(c, d, strict=True))

    # ---- fusion -------------------------------------------------------------------------
    def _fuse(self, m: Measurement) -> None:
        if isinstance(m, GpsFix):
            self._fuse_gps(m)
        elif isinstance(m, BaroSample):
            self._fuse_baro(m)
        elif isinstance(m, MagSample):
            if self.params.mag_field_ned_gauss is None:
                self._fuse_heading(m)
            else:
                self._fuse_mag(m)
        else:
            self._fuse_mocap(m)

    def _apply(self, key: str, y: tuple[float, ...], H: np.ndarray, r: tuple[float, ...],
               gate: float) -> bool:
        res = ekf.fuse(self.core, self.P, y, H, r, gate)
        self.core, self.P = res.nav, res.P
        self._reports[key] = res.report
        if res.report.fused:
            self._fused += 1
        else:
            self._rejected += 1
        return res.report.fused

    def _fuse_gps(self, m: GpsFix) -> None:
        p = self.params
        if m.fix_type < 3:
            return
        z = lla_to_ned(p.origin_lla, m.lat_deg, m.lon_deg, m.alt_m)
        pos = self.core.pos_ned_m
        rh = max(p.gps_pos_noise_m, m.eph_m) ** 2
        rv = max(p.gps_hgt_noise_m, m.epv_m) ** 2
        rvel = max(p.gps_vel_noise_m_s, m.speed_accuracy_m_s) ** 2
        if self._apply("gps_pos", tuple(z[i] - pos[i] for i in range(3)), ekf.rows(ekf.POS),
                       (rh, rh, rv), p.gps_pos_gate):
            self._last_aid_t = self.core_t
            self._last_hgt_t = self.core_t
        elif self.core_t - self._last_aid_t > p.gps_reset_timeout_s:
            self._reset_to(z, (rh, rh, rv), m.vel_ned_m_s, rvel)
            return
        vel = self.core.vel_ned_m_s
        self._apply("gps_vel", tuple(m.vel_ned_m_s[i] - vel[i] for i in range(3)),
                    ekf.rows(ekf.VEL), (rvel, rvel, rvel), p.gps_vel_gate)

    def _fuse_baro(self, m: BaroSample) -> None:
        p = self.params
        down = p.origin_lla[2] - altitude_from_pressure(m.pressure_pa)
        if self._apply("baro_hgt", (down - self.core.pos_ned_m[2],), ekf.rows(ekf.POS, (2,)),
                       (p.baro_noise_m ** 2,), p.baro_gate):
            self._last_hgt_t = self.core_t

    def _mag_heading(self, m: MagSample) -> tuple[float, float, np.ndarray]:
        """(measured yaw, estimated yaw, d yaw / d error-state) from the tilt-compensated field
        plus declination, with the estimated roll and pitch."""
        R = quat_to_dcm(self.core.q_ned_frd)
        mn = rotate(R, m.field_frd_gauss)           # body -> NED with the estimated attitude
        yaw, h = ekf.yaw_row(self.core)
        cy, sy = math.cos(yaw), math.sin(yaw)        # undo the estimated yaw: heading frame
        mx, my = cy * mn[0] + sy * mn[1], -sy * mn[0] + cy * mn[1]
        return self.params.mag_declination_rad - math.atan2(my, mx), yaw, h

    def _fuse_heading(self, m: MagSample) -> None:
        """Tilt-compensated magnetic heading plus declination (EKF2 heading fusion)."""
        p = self.params
        meas, yaw, h = self._mag_heading(m)
        fused = self._apply("mag", (wrap_pi(meas - yaw),), h[None, :],
                            (p.heading_noise_rad ** 2,), p.heading_gate)
        self._watch_mag(m, fused)

    def _watch_mag(self, m: MagSample, fused: bool) -> None:
        """After ``mag_reset_s`` of rejected magnetometer samples, reset the heading to it (EKF2
        resets its yaw to the magnetometer when mag fusion keeps failing its innovation test)."""
        if fused:
            self._mag_rejected_since = None
            return
        if self._mag_rejected_since is None:
            self._mag_rejected_since = self.core_t
            return
        if self.core_t - self._mag_rejected_since < self.params.mag_reset_s:
            return
        meas, yaw, _ = self._mag_heading(m)
        angle = wrap_pi(meas - yaw)
        turn = rotvec_to_quat((0.0, 0.0, angle))                  # about NED down
        self.core = self.core._replace(q_ned_frd=qnormalize(qmul(turn, self.core.q_ned_frd)))
        self.out = self.out._replace(q_ned_frd=qnormalize(qmul(turn, self.out.q_ned_frd)))
        P = self.P
        P[8, :] = 0.0
        P[:, 8] = 0.0
        P[8, 8] = max(self.params.heading_noise_rad, 0.1) ** 2
        c = self._corr                 # the output's past states did not turn: count it in
        self._corr = (c[0], c[1], c[2] + angle, *c[3:])
        self._yaw_resets += 1
        self._mag_rejected_since = None

    def _fuse_mag(self, m: MagSample) -> None:
        """The body-frame field against R^T m_earth (EKF2 3-axis fusion, no field/bias states).

        With q_true = exp(dtheta) q: m_body = R^T (I - [dtheta]x) m_e, so H_att = R^T [m_e]x.
        """
        p = self.params
        me = p.mag_field_ned_gauss
        R = quat_to_dcm(self.core.q_ned_frd)
        pred = rotate_inverse(R, me)
        Rm = np.array(R).reshape(3, 3)
        H = np.zeros((3, ekf.N))
        H[:, ekf.ATT] = Rm.T @ ekf.skew(np.asarray(me))
        r = p.mag_noise_gauss ** 2
        fused = self._apply("mag", tuple(m.field_frd_gauss[i] - pred[i] for i in range(3)), H,
                            (r, r, r), p.mag_gate)
        self._watch_mag(m, fused)

    def _fuse_mocap(self, m: MocapPose) -> None:
        p = self.params
        pos = self.core.pos_ned_m
        rp = p.mocap_pos_noise_m ** 2
        if self._apply("mocap_pos", tuple(m.pos_ned_m[i] - pos[i] for i in range(3)),
                       ekf.rows(ekf.POS), (rp, rp, rp), p.mocap_gate):
            self._last_aid_t = self.core_t
            self._last_hgt_t = self.core_t
        elif self.core_t - self._last_aid_t > p.mocap_reset_timeout_s:
            self._reset_to(m.pos_ned_m, (rp, rp, rp))
        ra = p.mocap_att_noise_rad ** 2
        self._apply("mocap_att", quat_to_rotvec(qmul(m.q_ned_frd, qconj(self.core.q_ned_frd))),
                    ekf.rows(ekf.ATT), (ra, ra, ra), p.mocap_gate)

    def _reset_to(self, pos_ned_m: Vec3, pos_var_m2: Vec3, vel_ned_m_s: Vec3 | None = None,
                  vel_var_m2_s2: float = 0.0) -> None:
        """Reset the position (and the velocity, when given) to a measurement whose fusion has
        failed its gate for too long (EKF2 resetHorizontalPositionTo / resetVerticalPositionTo /
        resetVelocityTo): the states jump to it, their covariance rows and columns are cleared
        and the diagonal set to the measurement's variance; the output predictor jumps by the
        same step (EKF2 applies the reset delta to its output buffer)."""
        core, out, P = self.core, self.out, self.P
        dp = tuple(pos_ned_m[i] - core.pos_ned_m[i] for i in range(3))
        dv = (0.0, 0.0, 0.0) if vel_ned_m_s is None else tuple(
            vel_ned_m_s[i] - core.vel_ned_m_s[i] for i in range(3))
        idx = [0, 1, 2] + ([3, 4, 5] if vel_ned_m_s is not None else [])
        var = list(pos_var_m2) + [vel_var_m2_s2] * 3
        for k, i in enumerate(idx):
            P[i, :] = 0.0
            P[:, i] = 0.0
            P[i, i] = var[k]
        self.core = core._replace(pos_ned_m=tuple(pos_ned_m),
                                  vel_ned_m_s=tuple(core.vel_ned_m_s[i] + dv[i] for i in range(3)))
        self.out = out._replace(
            pos_ned_m=tuple(out.pos_ned_m[i] + dp[i] for i in range(3)),
            vel_ned_m_s=tuple(out.vel_ned_m_s[i] + dv[i] for i in range(3)))
        c = self._corr                 # the output's past states did not jump: count it in
        self._corr = (*c[:3], *(c[3 + i] + dv[i] for i in range(3)),
                      *(c[6 + i] + dp[i] for i in range(3)))
        self._last_aid_t = self.core_t
        self._last_hgt_t = self.core_t
        self._pos_resets += 1
