"""``flightcore companion``: flightcore's position loop in front of a PX4-like autopilot."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from flightcore.errors import ConfigError
from tools.fly_cli import (
    TRAJ_HELP,
    add_flight_arguments,
    check_flight_args,
    exit_code,
    flight_inputs,
    fly_options,
    start_flight_process,
)

URL_HELP = ("udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT, "
            "serial:DEVICE[:BAUD] or /dev/ttyUSB0[:BAUD]")


def _companion(args: argparse.Namespace) -> int:
    from bridge.companion.safety import SafetyLimits
    from tools.companion.flight import CompanionCommander, CompanionOptions
    from tools.fly.plan import YawMode
    from tools.fly.report import render_text
    from tools.fly.urls import parse_url

    check_flight_args(args)
    if not 0.05 <= args.estimate_timeout <= 5.0:
        raise ConfigError(f"--estimate-timeout must be 0.05..5 s, got {args.estimate_timeout:g}")
    if not 0.1 <= args.max_error <= 100.0:
        raise ConfigError(f"--max-error must be 0.1..100 m, got {args.max_error:g}")
    est_hz = args.estimate_rate or min(2.0 * args.rate, 250.0)
    if not 5.0 <= est_hz <= 500.0:
        raise ConfigError(f"--estimate-rate must be 5..500 Hz, got {est_hz:g}")
    if args.listen:
        from tools.companion.listen import run_listen
        return run_listen(args, est_hz)
    if args.trajectory is None:
        raise ConfigError("give a TRAJECTORY, or --listen to take setpoints from the GCS link")
    shape, tlog = flight_inputs(args, "companion")
    fly = fly_options(args, parse_url(args.autopilot), tlog)
    opts = CompanionOptions(fly, parse_url(args.gcs) if args.gcs else None,
                            SafetyLimits(args.estimate_timeout, args.link_loss, args.max_error),
                            est_hz, args.controller)
    out = sys.stderr if args.json else sys.stdout
    start_flight_process(args)
    result = CompanionCommander(shape, YawMode(args.yaw), opts, out=out).run_companion()
    if args.json:
        print(json.dumps(result.json(), indent=2))
    else:
        print(render_text(result.flight))
        doc = result.json()
        if doc["latency_p50_ms"] is not None:
            print(f"  estimate -> setpoint latency: p50 {doc['latency_p50_ms']:.1f} ms, "
                  f"p99 {doc['latency_p99_ms']:.1f} ms (predicted over it)")
        print(f"  {result.hover_source}: hover {result.hover_thrust:.3f}, "
              f"estimated in flight {result.hover_estimate:.3f}")
        if result.stop:
            print(f"  stopped streaming: {result.stop}")
    return exit_code(result.flight.ok, result.flight.reason)


def register(subparsers: Any) -> None:
    """Add ``companion`` to the ``flightcore`` parser."""
    p = subparsers.add_parser(
        "companion", help="run flightcore's position loop in front of a PX4-like autopilot",
        description="Companion-computer mode: read the autopilot's estimate, run flightcore's "
                    "LQR position loop here at a fixed rate and send SET_ATTITUDE_TARGET "
                    "(quaternion, normalised thrust, body-rate feed-forward) in OFFBOARD; the "
                    "autopilot runs its attitude/rate loops and failsafes. A GCS link is "
                    "routed to the autopilot and back (ids kept). A stale estimate, lost "
                    "link, position error beyond --max-error or a GCS mode change stops the "
                    "stream and leaves the autopilot in its own failsafe/HOLD; Ctrl-C holds "
                    "and lands like `flightcore fly`.")
    p.add_argument("trajectory", metavar="TRAJECTORY", nargs="?", help=TRAJ_HELP)
    p.add_argument("--autopilot", required=True, metavar="URL",
                   help=f"the autopilot link: {URL_HELP} (PX4: its onboard link)")
    p.add_argument("--gcs", metavar="URL",
                   help=f"a ground-station link routed to the autopilot: {URL_HELP}")
    p.add_argument("--listen", action="store_true",
                   help="no built-in flight: fly the SET_POSITION_TARGET_LOCAL_NED setpoints a "
                        "GCS or script sends on the --gcs link (it arms and switches modes "
                        "itself, through us)")
    add_flight_arguments(p, rate_help="position-loop rate", prefix="companion")
    p.add_argument("--estimate-rate", type=float, default=0.0, metavar="HZ",
                   help="rate asked for ODOMETRY/HIGHRES_IMU (default 2x --rate, at most 250)")
    p.add_argument("--estimate-timeout", type=float, default=0.5, metavar="S",
                   help="estimate older than this stops the stream (default %(default)g s)")
    p.add_argument("--max-error", type=float, default=3.0, metavar="M",
                   help="position error beyond this stops the stream (default %(default)g m)")
    p.add_argument("--controller", default="default", help="controller: default | paper")
    p.add_argument("--sysid", type=int, default=None, metavar="K",
                   help="fly the autopilot with system id K (default: the first heard)")
    p.add_argument("--source-sysid", type=int, default=1,
                   help="our own system id: the autopilot's (default 1)")
    p.add_argument("--compid", type=int, default=191,
                   help="our component id (default 191, MAV_COMP_ID_ONBOARD_COMPUTER)")
    p.set_defaults(func=_companion)
