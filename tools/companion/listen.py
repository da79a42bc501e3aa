"""``flightcore companion --listen``: fly the position setpoints a GCS or script sends.

SET_POSITION_TARGET_LOCAL_NED from the GCS link (to the autopilot or to us) stops here (the
router intercepts it) and is decoded as the vehicle decodes it (``bridge.offboard``: type_mask,
LOCAL_NED/BODY_NED, extrapolated with its velocity and acceleration); our position loop flies
it and streams SET_ATTITUDE_TARGET while the setpoints stay fresh, so the script's own
OFFBOARD request is accepted by the autopilot (PX4: stream first). Everything else is routed:
the script arms, takes off and switches modes itself. Stale setpoints stop our stream (the
autopilot's offboard-loss failsafe takes over); the safety stops are those of a flight.

A GCS taking the autopilot out of OFFBOARD (HOLD, LAND, ...) stops our stream and we never
fight it. As with PX4 itself, the script can take it back: setpoints received after that stop
restart our stream (once the autopilot shows the other mode), and the script's own OFFBOARD
request is then accepted. The session ends when the autopilot disarms, or on Ctrl-C, which
holds and lands as ``flightcore fly`` does while the autopilot flies our stream.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from typing import Any

from pymavlink.dialects.v20 import common as mav

from bridge.companion.estimate import predict
from bridge.companion.safety import StopReason
from bridge.offboard import PositionSetpoint, decode_position_target
from flightcore.errors import FlightcoreError
from flightcore.frames import quat_to_euler
from tools.companion.flight import CompanionCommander, CompanionOptions, CompanionResult
from tools.fly.commander import FlightResult
from tools.fly.plan import Setpoint, TrajectorySpec, YawMode, resolve
from tools.fly.px4 import Px4Mode
from tools.fly.tracking import EMPTY

SETPOINT_FRESH_S = 0.5           # a GCS setpoint older than this is not flown [s]
HORIZON_S = 1.0                  # extrapolate a setpoint with its velocity this long at most


class ListenSource:
    """The newest GCS position setpoint, as a ``Setpoint`` at any time (our clock)."""

    def __init__(self, commander: CompanionCommander) -> None:
        self.c = commander
        self.sp: PositionSetpoint | None = None
        self.received = 0
        self.rejected = 0
        self._lock = threading.Lock()

    def on_gcs(self, msg: Any, t_rx: float) -> None:
        """Relay callback for GCS messages routed to us."""
        if msg.get_type() != "SET_POSITION_TARGET_LOCAL_NED":
            return
        att = self.c.state.intake.att
        yaw = 0.0 if att is None else quat_to_euler(att.q_ned_frd)[2]   # for BODY_NED
        sp = decode_position_target(msg, t_rx, yaw)
        if not isinstance(sp, PositionSetpoint):
            self.rejected += 1
            return
        with self._lock:
            self.sp = sp.with_jerk_from(self.sp)
            self.received += 1

    def fresh(self, now: float) -> bool:
        sp = self.sp
        return sp is not None and now - sp.t_s <= SETPOINT_FRESH_S

    def new_since(self, t_s: float) -> bool:
        """A setpoint received after our time ``t_s`` [s] (a stream started after a stop)."""
        sp = self.sp
        return sp is not None and sp.t_s > t_s and self.fresh(time.monotonic())

    def forget(self) -> None:
        """Drop the current setpoint (after a takeover the script must stream again)."""
        with self._lock:
            self.sp = None

    def __call__(self, now: float) -> Setpoint:
        sp, intake = self.sp, self.c.state.intake
        if sp is None or not intake.ready:
            p = intake.pos.pos_ned_m if intake.pos is not None else (0.0, 0.0, 0.0)
            return Setpoint(p)
        est = predict(intake, intake.t_s(), (0.0, 0.0, 0.0))
        t = sp.target(now, est, est.euler_rad[2], HORIZON_S)
        assert t.pos_ned_m is not None and t.vel_ned_m_s is not None
        return Setpoint(t.pos_ned_m, t.vel_ned_m_s, t.acc_ned_m_s2 or (0.0, 0.0, 0.0),
                        t.yaw_rad if t.yaw_rad is not None else est.euler_rad[2],
                        t.yaw_rate_rad_s or 0.0)


class ListenCommander(CompanionCommander):
    """Routes, and flies the GCS's setpoints until the autopilot disarms or Ctrl-C."""

    def __init__(self, opts: CompanionOptions) -> None:
        hover = resolve(TrajectorySpec("hover", 1.0))            # no plan is flown
        super().__init__(hover, YawMode.HOLD, opts, out=sys.stderr)
        self.listen = ListenSource(self)
        self.router.intercept = frozenset({mav.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED})
        self.streamer.gate = self.listen.fresh
        self.streamer.resume_when = self.listen.new_since
        self.streamer.on_stop.append(lambda _stop: self.listen.forget())
        self.streamer.on_resume.append(self._resumed)

    def _resumed(self) -> None:
        """A new stream after a takeover: the old takeover is history; say so."""
        if self.relay is not None:
            self.relay.takeover = ""
        self.statustext(mav.MAV_SEVERITY_INFO, "flightcore streaming again (new setpoints); "
                        "OFFBOARD on the script's request")

    def run(self) -> FlightResult:
        t_start = time.monotonic()
        reason, ok = "completed", False
        try:
            self.link.open()
            self._connect()
            assert self.relay is not None
            self.relay.on_local = self.listen.on_gcs
            self.streamer.start(self.listen)
            self._say("companion: listening for SET_POSITION_TARGET_LOCAL_NED on the GCS "
                      "link (Ctrl-C to stop)")
            armed_seen = False
            while True:
                self.check_link()
                armed_seen |= self.link.tel.armed
                if armed_seen and not self.link.tel.armed:
                    break                               # landed and disarmed: done
                time.sleep(0.05)
            ok = True
        except KeyboardInterrupt:
            reason = "interrupted (Ctrl-C)"
            if self.link.tel.armed and self.link.tel.mode is Px4Mode.OFFBOARD:
                self._say("companion: interrupted: holding and landing")
                self._recover_safely()
        except FlightcoreError as exc:
            reason = str(exc)
            self._say(f"companion: {reason}")
            stop = self.streamer.stop_reason
            if self.link.tel.armed:
                self._recover_safely()
            # the GCS taking its vehicle back (LAND, HOLD, ...) is how a listened flight ends
            ok = stop is not None and stop.reason is StopReason.MODE_CHANGED
        finally:
            self.streamer.stop()
            self.link.close()
        return FlightResult(ok and not self.link.tel.armed, reason, "listen", "offboard", (),
                            EMPTY, time.monotonic() - t_start, not self.link.tel.armed,
                            str(self.opts.tlog) if self.opts.tlog else None, self.streamer.sent,
                            {"gcs_setpoints": float(self.listen.received),
                             "gcs_setpoints_rejected": float(self.listen.rejected)})


def run_listen(args: argparse.Namespace, est_hz: float) -> int:
    """``flightcore companion --listen`` (needs ``--gcs``)."""
    from bridge.companion.safety import SafetyLimits
    from flightcore.errors import ConfigError
    from tools.fly.urls import parse_url
    from tools.fly_cli import exit_code, fly_options, start_flight_process

    if not args.gcs:
        raise ConfigError("--listen takes its setpoints from the --gcs link: give --gcs URL")
    if args.trajectory is not None:
        raise ConfigError("--listen flies the GCS's setpoints: give no TRAJECTORY")
    tlog = None if args.no_log or not args.log else args.log
    from pathlib import Path
    fly = fly_options(args, parse_url(args.autopilot), Path(tlog) if tlog else None)
    opts = CompanionOptions(fly, parse_url(args.gcs),
                            SafetyLimits(args.estimate_timeout, args.link_loss, args.max_error),
                            est_hz, args.controller)
    start_flight_process(args)
    result: CompanionResult = ListenCommander(opts).run_companion()
    doc = result.json()
    if args.json:
        print(json.dumps(doc, indent=2))
    else:
        print(f"listen: {'OK' if result.flight.ok else 'FAILED'} - {result.flight.reason}; "
              f"setpoints flown {result.flight.setpoints_sent}, from the GCS "
              f"{doc.get('gcs_setpoints')}" + (f"; stopped: {result.stop}" if result.stop
                                                 else ""))
    return exit_code(result.flight.ok, result.flight.reason)
