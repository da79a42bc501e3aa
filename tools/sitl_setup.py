"""What ``flightcore sitl`` builds from its parsed arguments, for one vehicle or a fleet host:
the runner's options, the in-process MQTT publisher's options and the publisher itself."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from flightcore.errors import FlightcoreError

# PX4 SITL's ports for --instance 0 (instance k adds k)
GCS_BIND, GCS_REMOTE, API_BIND, API_REMOTE = 18570, 14550, 14580, 14540


def _check_port(name: str, port: int) -> int:
    if not 0 <= port < 65536:
        raise FlightcoreError(f"{name} {port} out of range 0..65535")
    return port


def build_options(args: argparse.Namespace) -> Any:
    """RunnerOptions from the parsed CLI (FlightcoreError on bad values)."""
    import math

    from bridge.geo import Geo
    from bridge.runner import RunnerOptions, parse_addr
    from bridge.vehicle import VehicleSetup
    from flightcore.config import load_controller
    from flightcore.params import load_vehicle

    n = args.instance
    if not 0 <= n < 1000:
        raise FlightcoreError(f"--instance must be in 0..999, got {n}")
    sysid = 1 + n if args.sysid is None else args.sysid
    if not 1 <= sysid <= 255:
        raise FlightcoreError(f"--sysid must be in 1..255, got {sysid}")
    if not (math.isfinite(args.speed) and 0.01 <= args.speed <= 100.0):
        raise FlightcoreError(f"--speed must be in [0.01, 100], got {args.speed}")
    lat, lon, alt = args.home
    if not (-90 <= lat <= 90 and -180 <= lon <= 180 and math.isfinite(alt)):
        raise FlightcoreError(f"--home out of range: {lat} {lon} {alt}")
    if not (math.isfinite(args.watchdog_ms) and args.watchdog_ms >= 0):
        raise FlightcoreError("--watchdog-ms must be >= 0")
    if args.duration is not None and not args.duration > 0:
        raise FlightcoreError("--duration must be > 0")
    cfg = load_controller(args.controller)
    changes = {}
    if args.attitude_hz is not None:
        changes["attitude_hz"] = args.attitude_hz
    if args.position_hz is not None:
        changes["position_hz"] = args.position_hz
    if changes:
        cfg = cfg.with_values(**changes)
    from flightcore.cascade import Rates
    Rates(1000, cfg.position_hz, cfg.attitude_hz)          # ConfigError if they do not divide
    try:
        gcs_remote = parse_addr(args.gcs_remote) if args.gcs_remote else \
            ("127.0.0.1", GCS_REMOTE + n)
        api_remote = parse_addr(args.api_remote) if args.api_remote else \
            ("127.0.0.1", API_REMOTE + n)
    except ValueError as exc:
        raise FlightcoreError(str(exc)) from None
    gcs_port = _check_port("--gcs-port", GCS_BIND + n if args.gcs_port is None
                           else args.gcs_port)
    api_port = _check_port("--api-port", API_BIND + n if args.api_port is None
                           else args.api_port)
    airframe = with_yaw_damping(load_vehicle())
    plant = None
    sensors = None
    failures: tuple[Any, ...] = ()
    if args.scenario is not None:
        from sitl.scenario import load_scenario
        sc = load_scenario(args.scenario)
        if sc.plant_hz != 1000:
            raise FlightcoreError(f"scenario {args.scenario}: plant_hz must be 1000 here")
        plant = with_yaw_damping(sc.plant_params(airframe))  # the scenario's uncertainty
        sensors = sc.sensors
        airframe = with_yaw_damping(sc.vehicle(airframe))  # the model, as in flightcore sim
        failures = sc.rotor_failures            # injected t_s after the first liftoff
    key = None
    if args.signing_key is not None:
        from bridge.link import signing_key
        if not args.signing_key.strip():
            raise FlightcoreError("--signing-key must not be empty")
        key = signing_key(args.signing_key)
    if args.sensors is not None:
        from sitl.sensors import load_suite
        sensors = load_suite(args.sensors)
    setup = VehicleSetup(cfg, airframe, sysid=sysid, home=Geo(lat, lon, alt), plant=plant,
                         sensors=sensors, engine=args.engine, rotor_failures=failures)
    return RunnerOptions(setup, (args.bind, gcs_port), gcs_remote, (args.bind, api_port),
                         api_remote, speed=args.speed, log_path=args.log,
                         duration_s=args.duration, spin_us=args.spin_us,
                         realtime=args.realtime, signing_key=key,
                         watchdog_ms=args.watchdog_ms)


def build_mqtt(args: argparse.Namespace, sysid: int) -> Any:
    """BridgeOptions for ``--mqtt`` (None without it); FlightcoreError on bad values."""
    if args.mqtt is None:
        if args.commands:
            raise FlightcoreError("--commands needs --mqtt")
        return None
    import os

    from bridge.mqtt_vehicle import parse_mqtt_url, vehicle_options
    from tools.mqtt_cli import PASSWORD_ENV
    url = parse_mqtt_url(args.mqtt)
    password = os.environ.get(PASSWORD_ENV) or None
    if password is not None and not url.username:
        raise FlightcoreError(f"${PASSWORD_ENV} is set but the --mqtt URL has no USER@")
    if not args.mqtt_rate >= 0:
        raise FlightcoreError("--mqtt-rate must be >= 0")
    if args.mqtt_queue < 1:
        raise FlightcoreError("--mqtt-queue must be >= 1")
    try:
        import aiomqtt  # noqa: F401
    except ImportError:
        raise FlightcoreError("aiomqtt is not installed (pip install 'flightcore[mqtt]')") \
            from None
    return vehicle_options(url, sysid, commands=args.commands, password=password,
                           rate_hz=args.mqtt_rate, queue_size=args.mqtt_queue)


def make_mqtt(runner: Any, opts: Any) -> Any:
    """The MQTT publisher of ``runner``'s vehicle, fed by its send tap (not started)."""
    import logging

    from bridge.mqtt_vehicle import VehicleMqtt
    logging.basicConfig(level=logging.WARNING, stream=sys.stderr,
                        format="flightcore sitl: mqtt: %(message)s")
    for noisy in ("mqtt", "aiomqtt", "paho"):
        logging.getLogger(noisy).setLevel(logging.ERROR)
    from bridge.realtime import RT_PRIORITY_MQTT
    publisher = VehicleMqtt(opts, runner.inbox,
                            rt_priority=RT_PRIORITY_MQTT if runner.opts.realtime else 0,
                            between_ticks=runner.between_ticks)
    runner.on_send.append(publisher.on_send)
    return publisher


def with_yaw_damping(airframe: Any) -> Any:
    """The airframe with Mueller & D'Andrea's aerodynamic yaw damping where it sets none: the
    SITL vehicle models it (a spinning three-rotor vehicle settles on it)."""
    from dataclasses import replace

    from flightcore.rotorloss import YAW_DAMPING_NM_S_RAD
    if airframe.yaw_damping_nm_s_rad > 0.0:
        return airframe
    return replace(airframe, yaw_damping_nm_s_rad=YAW_DAMPING_NM_S_RAD)
