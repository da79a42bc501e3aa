"""Gate-rejection recovery: a position estimate the aiding keeps rejecting is reset to it
(PX4 EKF2 gps_control.cpp reset_timeout_max; ev_pos_control.cpp Ekf::updateEvPosFusion,
no_aid_timeout_max)."""

from __future__ import annotations

from flightcore.estimator import Estimator, EstimatorParams, ImuSample, MocapPose, NavState

G = 9.81


def _wrong_by(dz_m: float, p: EstimatorParams) -> Estimator:
    est = Estimator(p, NavState((0.0, 0.0, dz_m), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0)))
    est.P[:3, :3] *= 1e-6              # confident and wrong: every fix fails its gate
    est.P[3:6, 3:6] *= 1e-6
    return est


def _fly_at_rest(est: Estimator, seconds: float) -> None:
    for k in range(1, int(seconds * 1000) + 1):
        t = k / 1000.0
        est.imu(ImuSample(t, (0.0, 0.0, 0.0), (0.0, 0.0, -G)))
        if k % 5 == 0:
            est.measure(MocapPose(t, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0)))


def test_rejected_mocap_resets_position_after_timeout() -> None:
    p = EstimatorParams(gravity_m_s2=G, mocap_pos_noise_m=5e-4)
    est = _wrong_by(0.5, p)
    _fly_at_rest(est, 0.5)
    assert est.status().rejected > 0 and est.status().pos_resets == 0
    assert abs(est.nav().pos_ned_m[2] - 0.5) < 0.01     # still wrong before the timeout
    _fly_at_rest(est, 1.5)
    st = est.status()
    assert st.pos_resets == 1
    assert abs(est.nav().pos_ned_m[2]) < 0.005
    assert st.mocap_pos.fused and st.pos_valid
