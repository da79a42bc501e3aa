"""Sensor models: IMU, barometer, magnetometer, GPS, motion capture (pure, seeded).

    params   frozen dataclasses from TOML (``load_suite``: ideal | mocap | gps | FILE.toml)
    models   pure sample functions (params, state, truth, normals) -> (sample, state)
    noise    standard normals drawn in blocks from a seeded Generator
    rig      one vehicle's sensors at their rates, with latencies

The IMU alone (e.g. for a fault detector that must see what a real vehicle sees)::

    p = load_suite("gps").imu
    rng = np.random.default_rng(seed)
    st, z = models.imu_init(p, rng), GaussianBlocks(rng, models.IMU_NORMALS)
    sample, st = models.imu_sample(p, st, t, rate_frd, specific_force_frd, rotor_speeds,
                                   hover_speed, z.next())

or the whole rig through ``sitl.sensing.Sensing`` (offline) / ``bridge.sensed.SensedSimulator``
(``telemetry().imu`` in SITL).
"""

from sitl.sensors.params import PRESETS, SensorSuite, load_suite

__all__ = ["PRESETS", "SensorSuite", "load_suite"]
