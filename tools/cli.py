"""The ``flightcore`` command: one entry point, one module per subcommand group.

Each module listed in ``COMMAND_MODULES`` exposes ``register(subparsers)`` which adds its
sub-parser(s) and sets ``func`` (called with the parsed namespace, returning an exit code).
Modules keep heavy imports (control, matplotlib, pymavlink) inside their functions so that
``flightcore --help`` stays fast.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from bridge.realtime import leave_inherited, single_threaded_blas
from flightcore.errors import FlightcoreError

COMMAND_MODULES: tuple[str, ...] = (
    "tools.sim_cli",     # sim, paper
    "tools.sitl_cli",    # sitl
    "tools.fly_cli",     # fly, demo
    "tools.companion_cli",   # companion (position loop in front of an autopilot)
    "tools.log_cli",     # log summary|report|export|params
    "tools.mqtt_cli",    # mqtt (MAVLink telemetry -> MQTT)
    "tools.fleet_cli",   # fleet monitor (MQTT)
    "tools.sweep_cli",   # sweep (Monte-Carlo campaigns, locally or on Dask)
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="flightcore",
        description="Quadrotor flight stack: simulate, fly over MAVLink, analyse telemetry logs.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name == name:   # subcommand group not built yet
                continue
            raise
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; user errors print one line on stderr and return exit code 2."""
    single_threaded_blas()               # before NumPy is imported (bridge.realtime, rule 1)
    note = leave_inherited()
    if note:
        print(f"flightcore: {note}", file=sys.stderr)
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except FlightcoreError as exc:
        print(f"flightcore: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("flightcore: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
