"""``flightcore sitl``: the plant + cascade as a PX4-like MAVLink vehicle on UDP."""

from __future__ import annotations

import argparse
import contextlib
import json
import signal
import sys
from typing import Any

from flightcore.errors import FlightcoreError
from tools.sitl_setup import build_mqtt, build_options, make_mqtt

HOME = (47.397742, 8.545594, 488.0)


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "sitl", help="run the simulated vehicle as a MAVLink 2 / UDP vehicle (PX4 SITL ports)",
        description="Run plant + cascade in real time as a PX4-like MAVLink vehicle. GCS link "
                    "binds 18570+N and sends to 14550+N; API link binds 14580+N and sends to "
                    "14540+N; each answers whoever last talked to it. SIGUSR1 restarts the "
                    "loop-health record (steady state from then on).")
    p.add_argument("--instance", type=int, default=0, help="offset ports and sysid by N")
    p.add_argument("--sysid", type=int, default=None, help="MAVLink system id (default 1+N)")
    p.add_argument("--bind", default="127.0.0.1", help="address both links bind")
    p.add_argument("--gcs-port", type=int, default=None, help="GCS link local port")
    p.add_argument("--gcs-remote", default=None, metavar="HOST:PORT",
                   help="GCS link default peer (default 127.0.0.1:14550+N)")
    p.add_argument("--api-port", type=int, default=None, help="API link local port")
    p.add_argument("--api-remote", default=None, metavar="HOST:PORT",
                   help="API link default peer (default 127.0.0.1:14540+N)")
    p.add_argument("--speed", type=float, default=1.0, help="K x real time (lockstep)")
    p.add_argument("--controller", default="default", help="controller: default | paper")
    p.add_argument("--home", type=float, nargs=3, default=HOME, metavar=("LAT", "LON", "ALT_M"),
                   help="home latitude, longitude [deg] and altitude AMSL [m]")
    p.add_argument("--log", default=None, metavar="FILE.tlog", help="write a telemetry log")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="exit after S seconds of wall time")
    p.add_argument("--stats-json", default=None, metavar="FILE",
                   help="write loop health and counters as JSON on exit")
    p.add_argument("--attitude-hz", type=int, default=None,
                   help="override the controller's attitude (scheduler) rate [Hz]")
    p.add_argument("--position-hz", type=int, default=None,
                   help="override the controller's position-loop rate [Hz]")
    p.add_argument("--spin-us", type=float, default=0.0,
                   help="busy-wait this long before each deadline (lower jitter, more CPU)")
    p.add_argument("--scenario", default=None, metavar="NAME|FILE",
                   help="simulate the plant of this scenario (mass/drag/... as in "
                        "'flightcore sim'); the controller keeps the nominal model")
    p.add_argument("--sensors", default=None, metavar="ideal|mocap|gps|FILE.toml",
                   help="fly on sensor models + the estimator (default: the --scenario's "
                        "[sensors], else ideal = the true state); streams HIGHRES_IMU, "
                        "GPS_RAW_INT, ESTIMATOR_STATUS ... from them")
    p.add_argument("--signing-key", default=None, metavar="KEY",
                   help="MAVLink 2 signing: 64 hex digits, or a passphrase (SHA-256, as "
                        "MAVProxy's 'signing key'); unsigned messages other than HEARTBEAT "
                        "and RADIO_STATUS are then dropped and counted")
    p.add_argument("--engine", choices=("fast", "reference"), default="fast",
                   help="plant + cascade: fast (compiled, numba) or reference (plain Python)")
    p.add_argument("--realtime", action="store_true",
                   help="ask for SCHED_FIFO priority for the loop threads (Linux, root or "
                        "CAP_SYS_NICE); off by default: a real-time thread that falls behind "
                        "can starve other programs on the machine, such as its own GCS")
    p.add_argument("--watchdog-ms", type=float, default=0.0, metavar="MS",
                   help="when a control tick is this late, record every thread's stack and "
                        "the GC passes around it (in --stats-json; 0 = off)")
    g = p.add_argument_group("fleet and MQTT")
    g.add_argument("--count", type=int, default=None, metavar="N",
                   help="run N vehicles in supervised processes (see --processes), each "
                        "stepping its vehicles in one control loop: vehicle k (0..N-1) gets "
                        "the ports and sysid of --instance k (or of the given "
                        "--sysid/--*-port/--*-remote + k)")
    g.add_argument("--processes", type=int, default=None, metavar="P",
                   help="with --count: split the vehicles over P processes (default: one per "
                        "CPU; --processes N = one process per vehicle)")
    g.add_argument("--members", default=None, help=argparse.SUPPRESS)   # START:K, internal
    g.add_argument("--spacing", type=float, default=5.0, metavar="M",
                   help="with --count: vehicle k's home is k*M metres east of --home "
                        "(default %(default)g)")
    g.add_argument("--restart", type=int, default=0, metavar="K",
                   help="with --count: restart a vehicle that exits on its own up to K times "
                        "(default 0: report it, the others keep running)")
    g.add_argument("--mqtt", default=None, metavar="mqtt://[USER@]HOST:PORT[/PREFIX]",
                   help="publish the telemetry (as 'flightcore mqtt' on the GCS link would) from "
                        "inside the vehicle process; password from $FLIGHTCORE_MQTT_PASSWORD")
    g.add_argument("--mqtt-rate", type=float, default=10.0, metavar="HZ",
                   help="max rate per telemetry topic, 0 = no limit (default %(default)g)")
    g.add_argument("--mqtt-queue", type=int, default=1000, metavar="N",
                   help="messages kept while the broker is away; the oldest are dropped and "
                        "counted beyond that (default %(default)s)")
    g.add_argument("--commands", action="store_true",
                   help='with --mqtt: accept {"cmd": "arm|disarm|land|rtl|hold"} on '
                        "<prefix>/<sysid>/cmd as a COMMAND_LONG into the vehicle (anyone who can "
                        "publish there can!)")
    p.set_defaults(func=run)


def _start_mqtt(runner: Any, opts: Any) -> Any:
    """The in-process MQTT publisher of ``runner``'s vehicle, fed by its send tap."""
    publisher = make_mqtt(runner, opts)
    publisher.start()
    return publisher


def run(args: argparse.Namespace) -> int:
    if args.count is not None:
        from tools.fleet.group import run_group
        return run_group(args)
    if args.members is not None:
        from tools.fleet.host import run_host
        return run_host(args)
    from bridge.runner import Runner, signals_to_main_thread
    from tools.fleet.group import die_with_supervisor
    die_with_supervisor()
    opts = build_options(args)
    mqtt_opts = build_mqtt(args, opts.setup.sysid)
    try:
        runner = Runner(opts)
    except OSError as exc:
        raise FlightcoreError(f"cannot bind the links: {exc.strerror or exc}") from None
    with signals_to_main_thread():
        publisher = _start_mqtt(runner, mqtt_opts) if mqtt_opts is not None else None

    def on_signal(signum: int, frame: Any) -> None:
        runner.request_stop()

    def on_usr1(signum: int, frame: Any) -> None:
        runner.reanchor = True       # the control thread restarts its loop-health record

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    old[signal.SIGUSR1] = signal.signal(signal.SIGUSR1, on_usr1)
    try:
        with signals_to_main_thread():
            runner.start()
        print(runner.ready_line, flush=True)
        runner.wait()
    finally:
        report = runner.shutdown()
        if publisher is not None:
            publisher.stop()
        for s, h in old.items():
            signal.signal(s, h)
    stats = runner.stats()
    lines = [f"flightcore sitl: {line}" for line in report.lines()]
    if publisher is not None:
        m = stats["mqtt"] = publisher.stats()
        lines.append(f"flightcore sitl: mqtt: published {m['published']} rate_limited "
                     f"{m['rate_limited']} queue_dropped {m['queue_dropped']} unconfirmed "
                     f"{m['unconfirmed']} connects {m['connects']}"
                     + (f" error: {m['error']}" if m["error"] else ""))
    with contextlib.suppress(BrokenPipeError):   # stdout closed (e.g. piped into head)
        print("\n".join(lines), flush=True)
    if args.stats_json:
        try:
            with open(args.stats_json, "w") as f:
                json.dump(stats, f, indent=2, default=str)
        except OSError as exc:
            print(f"flightcore sitl: cannot write {args.stats_json}: {exc}", file=sys.stderr)
            return 1
    return 0
