"""Sensor models: IMU, barometer, magnetometer, GPS, motion capture (pure, seeded).

    params   frozen dataclasses from TOML (``load_suite``: ideal | mocap | gps | FILE.toml)
    models   pure sample functions (params, state, truth, normals) -> (sample, state)
    noise    standard normals drawn in blocks from a seeded Generator
    rig      one vehicle's sensors at their rates, with latencies
"""

from sitl.sensors.params import PRESETS, SensorSuite, load_suite

__all__ = ["PRESETS", "SensorSuite", "load_suite"]
