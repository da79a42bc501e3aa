"""``flightcore sitl --members START:K``: one process of a fleet, K vehicles on one loop.

Started by the ``--count`` supervisor (``tools.fleet.group``) with the group's options; vehicle
j (START <= j < START+K) gets exactly the options ``vehicle_argv`` gives it (ports, sysid and
home of ``--instance j``), and all of them run in one ``FleetHost``. Prints one ready line per
vehicle, each vehicle's loop health on exit and writes ``{"vehicles": [...]}`` (one stats
record per vehicle, with its sysid) to ``--stats-json``.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import sys
from pathlib import Path
from typing import Any

from flightcore.errors import FlightcoreError


def parse_members(text: str) -> tuple[int, int]:
    """``START:K`` to (start, k); FlightcoreError if malformed."""
    try:
        start, count = (int(x) for x in text.split(":"))
    except ValueError:
        raise FlightcoreError(f"--members expects START:K, got {text!r}") from None
    if start < 0 or count < 1:
        raise FlightcoreError(f"--members expects START >= 0 and K >= 1, got {text!r}")
    return start, count


def member_options(args: argparse.Namespace) -> list[tuple[Any, Any]]:
    """(RunnerOptions, MQTT options or None) of each vehicle of this process."""
    from tools.cli import build_parser
    from tools.fleet.group import vehicle_argv
    from tools.sitl_setup import build_mqtt, build_options

    start, count = parse_members(args.members)
    parser = build_parser()
    out = []
    for j in range(start, start + count):
        sysid, argv = vehicle_argv(args, j, Path(os.devnull))
        child = parser.parse_args(argv)
        out.append((build_options(child), build_mqtt(child, sysid)))
    return out


def run_host(args: argparse.Namespace) -> int:
    from bridge.fleet_host import FleetHost
    from bridge.mqtt_vehicle import MqttGroup
    from bridge.runner import signals_to_main_thread
    from tools.fleet.group import die_with_supervisor
    from tools.sitl_setup import make_mqtt

    die_with_supervisor()
    members = member_options(args)
    try:
        host = FleetHost([o for o, _ in members])
    except OSError as exc:
        raise FlightcoreError(f"cannot bind the links: {exc.strerror or exc}") from None
    publishers = [make_mqtt(r, m) if m is not None else None
                  for r, (_, m) in zip(host.runners, members, strict=True)]
    live = [p for p in publishers if p is not None]
    mqtt = (MqttGroup(live, live[0].rt_priority, live[0].between_ticks)   # one schedule
            if live else None)
    if mqtt is not None:
        with signals_to_main_thread():
            mqtt.start()    # one thread, one event loop for every vehicle's publisher

    def on_signal(signum: int, frame: Any) -> None:
        host.request_stop()

    def on_usr1(signum: int, frame: Any) -> None:
        host.reanchor = True       # every vehicle's loop-health record starts again

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    old[signal.SIGUSR1] = signal.signal(signal.SIGUSR1, on_usr1)
    try:
        with signals_to_main_thread():
            host.start()
        with contextlib.suppress(BrokenPipeError):
            print("\n".join(host.ready_lines), flush=True)
        host.wait()
    finally:
        reports = host.shutdown()
        if mqtt is not None:
            mqtt.stop()
        for s, h in old.items():
            signal.signal(s, h)
    stats = host.stats()
    lines = []
    for st, report, pub in zip(stats, reports, publishers, strict=True):
        lines += [f"flightcore sitl: sysid {st['sysid']}: {line}" for line in report.lines()]
        if pub is not None:
            st["mqtt"] = pub.stats()
    with contextlib.suppress(BrokenPipeError):
        print("\n".join(lines), flush=True)
    if args.stats_json:
        try:
            with open(args.stats_json, "w") as f:
                json.dump({"vehicles": stats}, f, indent=2, default=str)
        except OSError as exc:
            print(f"flightcore sitl: cannot write {args.stats_json}: {exc}", file=sys.stderr)
            return 1
    return 0
