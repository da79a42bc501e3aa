"""``flightcore fly`` (GCS-style trajectory commander) and ``flightcore demo``."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from bridge.realtime import RT_PRIORITY_CLIENT, set_fifo
from flightcore.errors import ConfigError

TRAJ_HELP = ("paper-helix, circle, figure-eight, square, hover, line, or a .csv/.json file of "
             "timed waypoints (t, north, east, down[, yaw] in s, m, rad; relative to the "
             "takeoff point on the ground; minimum-jerk between them)")


def check_flight_args(args: argparse.Namespace) -> None:
    """Validate the flight options ``add_flight_arguments`` adds (ConfigError with the reason),
    and ``--source-sysid``/``--sysid``/``--compid``."""
    if not 1.0 <= args.rate <= 500.0:
        raise ConfigError(f"--rate must be 1..500 Hz, got {args.rate:g}")
    if not 0.2 <= args.descent_speed <= 3.0:
        raise ConfigError(f"--descent-speed must be 0.2..3 m/s, got {args.descent_speed:g}")
    if not 0.5 <= args.link_loss <= 30.0 or not 0.0 <= args.link_wait <= 600.0:
        raise ConfigError("--link-loss must be 0.5..30 s and --link-wait 0..600 s")
    if not (1 <= args.source_sysid <= 255 and 0 <= args.compid <= 255):
        raise ConfigError("--source-sysid must be 1..255 and --compid 0..255")
    if args.sysid is not None and not 1 <= args.sysid <= 255:
        raise ConfigError(f"--sysid must be 1..255, got {args.sysid}")
    if not 0.5 <= args.takeoff_alt <= 100.0:
        raise ConfigError(f"--takeoff-alt must be 0.5..100 m, got {args.takeoff_alt:g}")


def flight_inputs(args: argparse.Namespace, prefix: str) -> tuple[Any, Path | None]:
    """The resolved trajectory shape and the tlog path (``out/flights/<prefix>_<time>.tlog``)."""
    from tools.fly.plan import TrajectorySpec, YawMode, resolve

    shape = resolve(TrajectorySpec(args.trajectory, args.duration, args.speed_scale,
                                   YawMode(args.yaw), args.ramp))
    tlog = None
    if not args.no_log:
        tlog = Path(args.log) if args.log else (
            Path("out") / "flights" / time.strftime(f"{prefix}_%Y%m%d_%H%M%S.tlog"))
    return shape, tlog


def fly_options(args: argparse.Namespace, endpoint: Any, tlog: Path | None) -> Any:
    """FlyOptions from the parsed flight arguments."""
    from tools.fly.commander import FlyOptions

    return FlyOptions(endpoint, args.rate, tlog, getattr(args, "mission", False),
                      args.takeoff_alt, args.timeout, args.health_timeout,
                      sysid=args.source_sysid, compid=args.compid, target_sysid=args.sysid,
                      link_loss_s=args.link_loss, link_wait_s=args.link_wait,
                      descent_speed_m_s=args.descent_speed,
                      progress=False if args.no_progress else None)


def exit_code(ok: bool, reason: str) -> int:
    if ok:
        return 0
    return 130 if reason.startswith("interrupted") else 1


def _fly(args: argparse.Namespace) -> int:
    from tools.fly.commander import Commander
    from tools.fly.plan import YawMode
    from tools.fly.report import render_text, to_json
    from tools.fly.urls import parse_url

    check_flight_args(args)
    shape, tlog = flight_inputs(args, "fly")
    endpoint = parse_url(args.connect)
    out = sys.stderr if args.json else sys.stdout
    start_flight_process(args)
    if args.fleet is not None:
        from tools.fleet.fly import fly_fleet
        return fly_fleet(args, endpoint)
    opts = fly_options(args, endpoint, tlog)
    result = Commander(shape, YawMode(args.yaw), opts, out=out).run()
    if args.json:
        print(json.dumps(to_json(result), indent=2))
    else:
        print(render_text(result))
    return exit_code(result.ok, result.reason)


def sigterm_as_interrupt() -> None:
    """SIGINT and SIGTERM land the vehicle (never leave it in OFFBOARD unobserved).

    SIGINT is installed explicitly: a process started in the background by a non-interactive
    shell inherits SIGINT ignored, and Python then never raises KeyboardInterrupt.
    """
    import signal

    def handler(_sig: int, _frame: object) -> None:
        raise KeyboardInterrupt

    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, handler)


def _demo(args: argparse.Namespace) -> int:
    from tools.fly.demo import run_demo

    sigterm_as_interrupt()
    if not 5.0 <= args.duration <= 50.0:
        raise ConfigError(f"--duration must be 5..50 s, got {args.duration:g}")
    return run_demo(args.duration, Path(args.out), progress=False if args.no_progress else None)


def add_flight_arguments(p: argparse.ArgumentParser, *, rate_help: str, prefix: str) -> None:
    """The flight options ``fly`` and ``companion`` share (timing, altitudes, log, waits)."""
    p.add_argument("--rate", type=float, default=50.0, metavar="HZ",
                   help=f"{rate_help} (default %(default)g)")
    p.add_argument("--log", metavar="FILE.tlog",
                   help="telemetry log, both directions "
                        f"(default out/flights/{prefix}_<time>.tlog)")
    p.add_argument("--no-log", action="store_true", help="do not record a tlog")
    p.add_argument("--json", action="store_true",
                   help="print the summary as JSON on stdout (progress goes to stderr)")
    p.add_argument("--duration", type=float, metavar="S",
                   help="duration of a built-in trajectory (default: its own)")
    p.add_argument("--speed-scale", type=float, default=1.0, metavar="K",
                   help="fly the same path K times faster (default 1)")
    p.add_argument("--ramp", type=float, default=3.0, metavar="S",
                   help="smooth speed-up/slow-down for trajectories that start or end moving "
                        "(default %(default)g s)")
    p.add_argument("--yaw", choices=("hold", "path", "velocity"), default="hold",
                   help="hold: keep the takeoff heading; path: the trajectory's yaw; velocity: "
                        "face the direction of travel (default hold)")
    p.add_argument("--takeoff-alt", type=float, default=2.5, metavar="M",
                   help="takeoff altitude above the ground (default %(default)g m)")
    p.add_argument("--descent-speed", type=float, default=1.0, metavar="M_S",
                   help="after the trajectory, come down to the takeoff altitude in OFFBOARD "
                        "at this average speed before LAND, when more than 1 m above it "
                        "(default %(default)g m/s; peak 1.9x)")
    p.add_argument("--timeout", type=float, default=10.0, metavar="S",
                   help="heartbeat wait (default %(default)g s)")
    p.add_argument("--health-timeout", type=float, default=60.0, metavar="S",
                   help="wait for healthy sensors and a position (default %(default)g s)")
    p.add_argument("--link-loss", type=float, default=2.0, metavar="S",
                   help="no telemetry this long = link lost: stop streaming, ask for HOLD and "
                        "LAND (default %(default)g s)")
    p.add_argument("--link-wait", type=float, default=15.0, metavar="S",
                   help="after a link loss keep asking for HOLD/LAND and wait this long for "
                        "the link (default %(default)g s)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--realtime", action="store_true",
                   help="run this process's threads at SCHED_FIFO priority "
                        f"{RT_PRIORITY_CLIENT} (Linux, root or CAP_SYS_NICE; below the "
                        "vehicle's --realtime loop), so a busy machine cannot delay the "
                        "setpoint stream")


def start_flight_process(args: argparse.Namespace) -> None:
    """Signals that land the vehicle, and ``--realtime``: call before any thread starts
    (threads inherit the scheduling policy of the thread that creates them)."""
    sigterm_as_interrupt()
    if args.realtime:
        refused = set_fifo(RT_PRIORITY_CLIENT, inherit=True)    # its helper threads too
        if refused:
            print(f"flightcore: --realtime not granted ({refused}); normal priority",
                  file=sys.stderr)



def register(subparsers: Any) -> None:
    """Add ``fly`` and ``demo`` to the ``flightcore`` parser."""
    p = subparsers.add_parser(
        "fly", help="fly a trajectory on a PX4-like vehicle over MAVLink (OFFBOARD or mission)",
        description="Connect to a PX4-like vehicle (flightcore sitl, PX4 SITL, a real one), arm, "
                    "take off, stream position+velocity+acceleration setpoints in OFFBOARD (or "
                    "upload a mission), land and disarm; records a .tlog and prints the "
                    "tracking error measured from the vehicle's LOCAL_POSITION_NED. Ctrl-C or "
                    "a lost link holds and lands the vehicle.")
    p.add_argument("trajectory", metavar="TRAJECTORY", help=TRAJ_HELP)
    p.add_argument("--connect", default="udpin:0.0.0.0:14540", metavar="URL",
                   help="udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT, "
                        "serial:DEVICE[:BAUD] or /dev/ttyUSB0[:BAUD] (default %(default)s, "
                        "PX4 SITL's offboard API link)")
    p.add_argument("--mission", action="store_true",
                   help="upload the waypoints as a mission and fly AUTO.MISSION")
    add_flight_arguments(p, rate_help="setpoint rate", prefix="fly")
    p.add_argument("--sysid", type=int, default=None, metavar="K",
                   help="fly the vehicle with system id K (a link shared by several vehicles; "
                        "default: the first autopilot heard)")
    p.add_argument("--source-sysid", type=int, default=255,
                   help="our own MAVLink system id (default 255)")
    p.add_argument("--fleet", type=int, default=None, metavar="N",
                   help="fly the trajectory on N vehicles at once: vehicle k (0..N-1) on the "
                        "--connect port + k (flightcore sitl --count N: --instance k's ports), "
                        "sysid --sysid + k when given; each relative to its own takeoff point")
    p.add_argument("--spacing", type=float, default=5.0, metavar="M",
                   help="with --fleet: the east offset between neighbouring vehicles' homes, "
                        "as given to flightcore sitl --count (reported; default %(default)g)")
    p.add_argument("--compid", type=int, default=190,
                   help="our MAVLink component id (default 190, MAV_COMP_ID_MISSIONPLANNER)")
    p.set_defaults(func=_fly)

    d = subparsers.add_parser(
        "demo", help="start the SITL vehicle, fly the paper helix over MAVLink, report",
        description="The one-command demo: starts `flightcore sitl` as a subprocess, flies a "
                    "shortened paper helix through `flightcore fly` over UDP loopback, stops "
                    "the vehicle and runs the log report on the recorded tlog (table + plots).")
    d.add_argument("--duration", type=float, default=20.0, metavar="S",
                   help="helix duration (default %(default)g s of the paper's 50 s)")
    d.add_argument("--out", default="out/demo", metavar="DIR",
                   help="output directory (default %(default)s)")
    d.add_argument("--no-progress", action="store_true", help="no progress bar")
    d.set_defaults(func=_demo)
