"""Sensor models: noise densities and bias random walks recovered from long samples (overlapping
Allan deviation), seeded reproducibility, GPS latency and fix loss, TOML errors."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from flightcore.errors import ConfigError
from flightcore.estimator.geo import altitude_from_pressure, lla_to_ned
from sitl.sensors import load_suite, models
from sitl.sensors.noise import GaussianBlocks
from sitl.sensors.params import GpsParams, ImuParams, SensorSuite
from sitl.sensors.rig import SensorRig

G = 9.81
HOVER = (0.0, 0.0, 0.0, 0.0, -10.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.3, 0.0)


def allan_dev(y: np.ndarray, rate_hz: float, tau_s: float) -> float:
    """Overlapping Allan deviation of rate samples ``y`` at cluster time ``tau_s``."""
    m = round(tau_s * rate_hz)
    theta = np.concatenate(([0.0], np.cumsum(y))) / rate_hz
    d = theta[2 * m:] - 2.0 * theta[m:-m] + theta[:-2 * m]
    return float(np.sqrt(np.mean(d * d) / (2.0 * tau_s * tau_s)))


def imu_series(p: ImuParams, n: int, seed: int = 3) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    st = models.imu_init(p, rng)
    z = GaussianBlocks(rng, models.IMU_NORMALS)
    gyro, acc = np.empty((n, 3)), np.empty((n, 3))
    for k in range(n):
        s, st = models.imu_sample(p, st, k / p.rate_hz, (0.0, 0.0, 0.0), (0.0, 0.0, -G),
                                  (500.0,) * 4, 500.0, z.next())
        gyro[k], acc[k] = s.gyro_frd_rad_s, s.accel_frd_m_s2
    return gyro, acc


def test_gaussian_blocks_stream_does_not_depend_on_the_block_size():
    """The refill size is a latency choice only (small blocks: no long refill in a tick)."""
    big = GaussianBlocks(np.random.default_rng(11), models.IMU_NORMALS, rows=4096)
    small = GaussianBlocks(np.random.default_rng(11), models.IMU_NORMALS, rows=7)
    default = GaussianBlocks(np.random.default_rng(11), models.IMU_NORMALS)
    for _ in range(5000):
        row = big.next()
        assert small.next() == row and default.next() == row


def test_imu_tap_sets_up_before_its_first_sample(monkeypatch: pytest.MonkeyPatch) -> None:
    """The vehicle's IMU reads its preset and draws its turn-on errors when built: its first
    sample comes inside a real-time tick (a lazy set-up there was a 20 ms tick at liftoff)."""
    from flightcore.params import load_vehicle
    from sitl.sensors import imu_tap

    tap = imu_tap.ImuTap(seed=3)

    def no_disk(*_: object) -> None:
        raise AssertionError("the first sample read the preset")
    monkeypatch.setattr(imu_tap, "load_suite", no_disk)
    monkeypatch.setattr(imu_tap, "imu_init", no_disk)
    s = tap.sample(0.002, 500.0, (0.0, 0.0, 0.0), (0.0, 0.0, -9.81), (400.0,) * 4,
                   load_vehicle())
    monkeypatch.undo()
    again = imu_tap.ImuTap(seed=3)                        # same seed, same first sample
    assert again.sample(0.002, 500.0, (0.0, 0.0, 0.0), (0.0, 0.0, -9.81), (400.0,) * 4,
                        load_vehicle()) == s


def test_white_noise_density_recovered_by_allan_deviation():
    # Allan deviation of white rate noise N: sigma(tau) = N / sqrt(tau).
    p = ImuParams(rate_hz=1000, gyro_noise_rad_s_rthz=3.4e-4, accel_noise_m_s2_rthz=4e-3)
    gyro, acc = imu_series(p, 60_000)
    for tau in (0.01, 0.1):
        for axis in range(3):
            n_g = allan_dev(gyro[:, axis], p.rate_hz, tau) * math.sqrt(tau)
            n_a = allan_dev(acc[:, axis], p.rate_hz, tau) * math.sqrt(tau)
            assert n_g == pytest.approx(3.4e-4, rel=0.1)
            assert n_a == pytest.approx(4e-3, rel=0.1)


@pytest.mark.slow
def test_white_noise_density_recovered_by_psd():
    # One-sided PSD of discrete white noise with sigma = N sqrt(fs) is 2 N^2 (Welch average).
    from scipy.signal import welch

    p = ImuParams(rate_hz=1000, gyro_noise_rad_s_rthz=3.4e-4)
    gyro, _ = imu_series(p, 60_000)
    _, pxx = welch(gyro[:, 0], fs=p.rate_hz, nperseg=4096)
    assert math.sqrt(np.mean(pxx[10:-10]) / 2.0) == pytest.approx(3.4e-4, rel=0.05)


@pytest.mark.slow
def test_bias_random_walk_recovered_by_allan_deviation():
    # Allan deviation of a rate random walk K: sigma(tau) = K sqrt(tau / 3).
    p = ImuParams(rate_hz=100, gyro_bias_rw_rad_s2_rthz=4e-5, accel_bias_rw_m_s3_rthz=6e-3)
    gyro, acc = imu_series(p, 200_000)           # 2000 s
    tau = 20.0
    k_g = np.mean([allan_dev(gyro[:, i], p.rate_hz, tau) for i in range(3)]) / math.sqrt(tau / 3)
    k_a = np.mean([allan_dev(acc[:, i], p.rate_hz, tau) for i in range(3)]) / math.sqrt(tau / 3)
    assert k_g == pytest.approx(4e-5, rel=0.25)
    assert k_a == pytest.approx(6e-3, rel=0.25)


def test_scale_error_and_turn_on_bias_are_drawn_once():
    p = ImuParams(gyro_scale_error=0.01, gyro_turn_on_bias_rad_s=0.01)
    st = models.imu_init(p, np.random.default_rng(1))
    s, st2 = models.imu_sample(p, st, 0.0, (1.0, 0.0, 0.0), (0.0, 0.0, -G), (0.0,) * 4, 500.0,
                               [0.0] * 12)
    assert s.gyro_frd_rad_s[0] == pytest.approx(st.gyro_scale[0] + st.gyro_bias_rad_s[0])
    assert st2.gyro_scale == st.gyro_scale and st2.gyro_bias_rad_s == st.gyro_bias_rad_s


def test_vibration_scales_with_rotor_speed_squared():
    p = ImuParams(vibration_accel_m_s2=1.0)
    st = models.imu_init(p, np.random.default_rng(2))

    def rms(speed: float) -> float:
        s_, out = st, []
        for k in range(2000):
            smp, s_ = models.imu_sample(p, s_, k / 1000, (0.0,) * 3, (0.0, 0.0, 0.0),
                                        (speed,) * 4, 500.0, [0.0] * 12)
            out.append(smp.accel_frd_m_s2[0])
        return float(np.sqrt(np.mean(np.square(out))))

    assert rms(0.0) == 0.0
    assert rms(707.1) / rms(500.0) == pytest.approx(2.0, rel=0.1)


def _rig(suite: SensorSuite, seed: int) -> list[tuple]:
    rig = SensorRig(suite, 1000, 500.0, seed)
    out = []
    for k in range(500):
        imu, meas = rig.tick(k / 1000, HOVER, (500.0,) * 4, (0.0, 0.0, -G))
        out.append((imu, tuple(meas)))
    return out


def test_seeded_reproducibility():
    suite = load_suite("gps")
    assert _rig(suite, 7) == _rig(suite, 7)
    assert _rig(suite, 7) != _rig(suite, 8)


def test_each_sensor_has_its_own_stream():
    # Adding the mocap source must not change the IMU's noise.
    gps = load_suite("gps")
    both = replace(gps, mocap=load_suite("mocap").mocap)
    a = [s[0] for s in _rig(gps, 5)]
    b = [s[0] for s in _rig(both, 5)]
    assert a == b


def test_gps_rate_latency_and_outage():
    suite = load_suite("gps")
    suite = replace(suite, gps=replace(suite.gps, outages_s=((1.0, 2.0),)))
    rig = SensorRig(suite, 1000, 500.0, 1)
    fixes = []
    for k in range(3000):
        t = k / 1000
        _, meas = rig.tick(t, HOVER, (500.0,) * 4, (0.0, 0.0, -G))
        fixes += [(t, m) for m in meas if type(m).__name__ == "GpsFix"]
    assert 3 * 8 - 2 <= len(fixes) <= 3 * 8
    for t_arrival, fix in fixes:
        assert t_arrival - fix.t_s == pytest.approx(0.15, abs=1e-3)
        assert (fix.fix_type == 0) == (1.0 <= fix.t_s < 2.0)
    good = [f for _, f in fixes if f.fix_type == 3]
    ned = [lla_to_ned(suite.home.lla(), f.lat_deg, f.lon_deg, f.alt_m) for f in good]
    assert max(abs(n[0]) for n in ned) < 0.2
    assert max(abs(n[2] + 10.0) for n in ned) < 0.3


def test_gps_markov_stationary_sigma():
    p = GpsParams()
    st, z = models.GpsState(), GaussianBlocks(np.random.default_rng(4), models.GPS_NORMALS)
    err = []
    for k in range(40_000):
        _, st = models.gps_sample(p, st, (47.0, 8.0, 400.0), k / 8, (0.0,) * 3, (0.0,) * 3,
                                  z.next())
        err.append(st.pos_err_ned_m[0])
    assert float(np.std(err)) == pytest.approx(p.pos_sigma_m(), rel=0.05)


def test_baro_and_mag_truth_plus_noise():
    suite = load_suite("gps")
    rig = SensorRig(suite, 1000, 500.0, 1)
    alts, fields = [], []
    for k in range(5000):
        _, meas = rig.tick(k / 1000, HOVER, (500.0,) * 4, (0.0, 0.0, -G))
        for m in meas:
            if type(m).__name__ == "BaroSample":
                alts.append(altitude_from_pressure(m.pressure_pa))
            if type(m).__name__ == "MagSample":
                fields.append(m.field_frd_gauss)
    assert np.mean(alts) == pytest.approx(suite.home.alt_m + 10.0, abs=0.05)
    assert 0.05 < np.std(alts) < 0.12                      # 1 Pa at ~12 Pa/m
    f = np.mean(fields, axis=0)
    heading = math.atan2(-f[1], f[0])                      # level: yaw - declination
    assert heading == pytest.approx(0.3 - math.radians(3.0), abs=0.02)
    assert np.linalg.norm(f) == pytest.approx(0.483, rel=0.02)


@pytest.mark.parametrize("name", ["ideal", "mocap", "gps"])
def test_presets_load(name):
    s = load_suite(name)
    assert s.name == name and s.is_ideal == (name == "ideal")


@pytest.mark.parametrize(("text", "match"), [
    ("[imu]\nrate_hz = 1000\n[gps]\nbogus = 1\n[mag]\n", "unknown key"),
    ("[imu]\nrate_hz = 0\n[gps]\n[mag]\n", "positive integer"),
    ("[imu]\ngyro_noise_rad_s_rthz = -1\n[gps]\n[mag]\n", ">= 0"),
    ("[gps]\n", "needs an \\[imu\\]"),
    ("[imu]\n[mag]\n", "needs \\[gps\\] or \\[mocap\\]"),
    ("[imu]\n[gps]\noutages_s = [[3, 1]]\n[mag]\n", "outages_s"),
    ("[estimator]\nnope = 1\n[imu]\n[gps]\n[mag]\n", "estimator"),
    ("[radar]\n", "unknown table"),
])
def test_bad_suite_files(tmp_path, text, match):
    f = tmp_path / "s.toml"
    f.write_text(text)
    with pytest.raises(ConfigError, match=match):
        load_suite(str(f))


def test_unknown_preset_names_the_choices():
    with pytest.raises(ConfigError, match="ideal, mocap, gps"):
        load_suite("lidar")
