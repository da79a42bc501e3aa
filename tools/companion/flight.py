"""The companion flight: the fly commander's sequence with our position loop in front.

Differences from ``flightcore fly`` (everything else is its ``Commander``): the link identifies
as MAV_COMP_ID_ONBOARD_COMPUTER; on connect it asks for the estimate streams and reads
MPC_THR_HOVER (fallback: the airframe model's hover thrust, refined in flight); the stream is
SET_ATTITUDE_TARGET from ``AttitudeStreamer``; a GCS link is routed through ``Relay``. A safety
stop (stale estimate, link lost, position error, someone else took the autopilot out of
OFFBOARD) ends streaming and leaves the autopilot alone in its own failsafe/HOLD; we keep
routing for the GCS until the autopilot disarms, its link stays silent, or Ctrl-C. Ctrl-C
while we fly holds and lands exactly as ``flightcore fly`` does.
"""

from __future__ import annotations

import contextlib
import statistics
import sys
import time
from dataclasses import dataclass, field
from typing import Any, TextIO

from pymavlink.dialects.v20 import common as mav

from bridge.companion import estimate as est
from bridge.companion import inner, thrust
from bridge.companion.pilot import Pilot
from bridge.companion.relay import Relay, statustext_chunks
from bridge.companion.router import Router
from bridge.companion.safety import SafetyLimits, Stop, StopReason
from flightcore.config import load_controller
from flightcore.params import load_vehicle
from tools.companion.streamer import AttitudeStreamer, CompanionState
from tools.fly.commander import Commander, FlightResult, FlyOptions
from tools.fly.link import LinkError, open_connection
from tools.fly.plan import Shape, YawMode
from tools.fly.urls import Endpoint

ONBOARD_COMPUTER = mav.MAV_COMP_ID_ONBOARD_COMPUTER
PARAM_WAIT_S = 2.0
HOVER_PARAM = "MPC_THR_HOVER"
PX4_ATT_P = ("MC_ROLL_P", "MC_PITCH_P")                  # PX4's attitude P gains [1/s]
FC_ATT_PD = ("FC_KP_ROLL", "FC_KD_ROLL", "FC_KP_PITCH", "FC_KD_PITCH")   # flightcore sitl's
PARAMS_READ = (HOVER_PARAM, *PX4_ATT_P, *FC_ATT_PD)
ESTIMATE_WAIT_S = 3.0


class SafetyStopError(LinkError):
    """flightcore stopped streaming for a safety reason."""


@dataclass(frozen=True, slots=True)
class CompanionOptions:
    """``flightcore companion`` options (``fly`` holds the autopilot link and flight ones)."""

    fly: FlyOptions
    gcs: Endpoint | None = None
    limits: SafetyLimits = field(default_factory=SafetyLimits)
    estimate_hz: float = 100.0
    controller: str = "default"


@dataclass(frozen=True, slots=True)
class CompanionResult:
    """The flight result plus the companion's own figures."""

    flight: FlightResult
    stop: str
    hover_thrust: float
    hover_source: str
    hover_estimate: float
    latency_ms: tuple[float, ...]
    horizon_ms: tuple[float, ...]
    routed: dict[str, int] = field(default_factory=dict)
    resumes: int = 0                 # streams restarted after a takeover (--listen)
    clock: str = ""                  # where the vehicle clock came from at the end
    attitude_p: str = ""             # the autopilot's attitude P gains we lead, and their source

    def json(self) -> dict[str, Any]:
        from tools.fly.report import to_json

        def pct(values: tuple[float, ...], q: float) -> float | None:
            if not values:
                return None
            s = sorted(values)
            return s[min(len(s) - 1, int(q * len(s)))]

        doc = to_json(self.flight)
        for key in ("target_rmse_m", "target_max_error_m", "target_samples"):
            doc.pop(key, None)      # the autopilot flies our attitude, not a position target
        doc.update(stop=self.stop or None, hover_thrust=self.hover_thrust,
                   hover_source=self.hover_source, hover_estimate=self.hover_estimate,
                   latency_p50_ms=pct(self.latency_ms, 0.5),
                   latency_p99_ms=pct(self.latency_ms, 0.99),
                   latency_mean_ms=statistics.fmean(self.latency_ms) if self.latency_ms
                   else None,
                   horizon_p50_ms=pct(self.horizon_ms, 0.5), routed=self.routed,
                   resumes=self.resumes, vehicle_clock=self.clock or None,
                   attitude_p=self.attitude_p or None)
        return doc


class CompanionCommander(Commander):
    """Flies ``shape`` on the autopilot at ``opts.fly.endpoint`` with our position loop."""

    def __init__(self, shape: Shape, yaw_mode: YawMode, opts: CompanionOptions,
                 out: TextIO = sys.stdout, err: TextIO = sys.stderr) -> None:
        super().__init__(shape, yaw_mode, opts.fly, out)
        self.copts = opts
        self.err = err
        self.link.heartbeat_type = (mav.MAV_TYPE_ONBOARD_CONTROLLER, mav.MAV_AUTOPILOT_INVALID)
        model = load_vehicle()
        self.model = model
        self.scale = thrust.from_model(model)
        self.pilot = Pilot(load_controller(opts.controller), model, self.scale, opts.fly.rate_hz)
        self.state = CompanionState()
        self.router = Router((opts.fly.sysid, opts.fly.compid))
        self.relay: Relay | None = None
        self.streamer: AttitudeStreamer = AttitudeStreamer(
            self.link, opts.fly.rate_hz, self.pilot, self.state, opts.limits,
            takeover=lambda: self.relay.takeover if self.relay is not None else "", err=err)
        self.streamer.on_stop.append(self._announce_stop)
        self._param_values: dict[str, float] = {}      # PARAMS_READ as the autopilot sent them
        self.link.taps.append(self._on_autopilot)

    # -- receive -----------------------------------------------------------------------------
    def _on_autopilot(self, msg: Any, t_rx: float) -> None:
        """Receiver-thread tap: estimate intake, MPC_THR_HOVER, routing to the GCS."""
        if self.relay is not None:
            self.relay.from_autopilot(msg, t_rx)
        tel = self.link.tel
        if (msg.get_srcSystem(), msg.get_srcComponent()) != (tel.sysid, tel.compid) \
                or tel.sysid == 0:
            return
        parts = est.decode(msg, t_rx)
        if not parts and msg.get_type() == "PARAM_VALUE" and msg.param_id in PARAMS_READ:
            self._param_values[msg.param_id] = float(msg.param_value)
        state = self.state
        for part in parts:
            state.intake = est.intake(state.intake, part)
            state.clock.add(part.t_s, part.t_rx_s)

    # -- announce ----------------------------------------------------------------------------
    def statustext(self, severity: int, text: str) -> None:
        """STATUSTEXT from us on both links, and the same line on stderr."""
        print(f"companion: {text}", file=self.err, flush=True)
        for piece in statustext_chunks(text):
            if self.relay is not None:
                self.relay.statustext(severity, piece)
            with contextlib.suppress(OSError, AttributeError):   # link not open yet
                self.link.send("statustext_send", severity, piece.encode())

    def _announce_stop(self, stop: Stop) -> None:
        self.statustext(mav.MAV_SEVERITY_CRITICAL,
                        f"flightcore stopped streaming: {stop.text()}; autopilot keeps "
                        "control (its failsafe/HOLD)")

    # -- the sequence ------------------------------------------------------------------------
    def _connect(self) -> None:
        gcs = self.copts.gcs
        if gcs is not None:
            conn = open_connection(gcs, self.opts.sysid, self.opts.compid)
            self.relay = Relay(conn, self.router, self.link.send_raw)
            self.relay.start()
        super()._connect()
        hz = self.copts.estimate_hz
        for msg_id in (mav.MAVLINK_MSG_ID_ODOMETRY, mav.MAVLINK_MSG_ID_HIGHRES_IMU):
            self.link.request_interval(msg_id, hz)
        self._read_params()
        if not self.link.wait_for(lambda: self._odometry_flowing(), ESTIMATE_WAIT_S / 2):
            # no ODOMETRY: the split estimate at the same rate
            for msg_id in (mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                           mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION):
                self.link.request_interval(msg_id, hz)
        if not self.link.wait_for(lambda: self.state.intake.ready, ESTIMATE_WAIT_S):
            raise LinkError("no estimate from the autopilot (ODOMETRY or LOCAL_POSITION_NED "
                            "+ ATTITUDE_QUATERNION)")

    def _odometry_flowing(self) -> bool:
        item = self.link.tel.latest.get("ODOMETRY")
        return item is not None and time.monotonic() - item[1] < 0.5 and \
            self.state.intake.count > 20

    def _read_params(self) -> None:
        """MPC_THR_HOVER (the thrust scale) and the attitude P gains (the lead of the held
        attitude target): PX4's MC_ROLL_P/MC_PITCH_P, else flightcore sitl's FC_K*_ROLL/PITCH,
        else our own controller config's."""
        for name in PARAMS_READ:
            self.link.send("param_request_read_send", *self.link.target, name.encode(), -1)
        vals = self._param_values
        self.link.wait_for(lambda: HOVER_PARAM in vals and (
            all(n in vals for n in PX4_ATT_P) or all(n in vals for n in FC_ATT_PD)),
            PARAM_WAIT_S)
        hover = vals.get(HOVER_PARAM)
        scale = None if hover is None else thrust.from_param(hover, self.model)
        if scale is None:
            self.statustext(mav.MAV_SEVERITY_WARNING,
                            f"flightcore: no MPC_THR_HOVER, {self.scale.describe()}, "
                            "refined online")
        else:
            self.scale = scale
            self.pilot.set_scale(scale)
            self.statustext(mav.MAV_SEVERITY_INFO, f"flightcore: {scale.describe()}")
        gains = None
        if all(n in vals for n in PX4_ATT_P):
            gains = inner.from_px4(*(vals[n] for n in PX4_ATT_P))
        if gains is None and all(n in vals for n in FC_ATT_PD):
            gains = inner.from_pd(*(vals[n] for n in FC_ATT_PD))
        if gains is not None:
            self.pilot.set_inner(gains)
        self.statustext(mav.MAV_SEVERITY_INFO, f"flightcore: {self.pilot.inner.describe()}")

    def check_link(self) -> None:
        """The fly checks, with a silent link handled as a safety stop (never fly's
        ask-to-land: the autopilot's own failsafe owns a lost companion link)."""
        s = self.streamer
        age = self.link.age_s()
        streaming = s.running or s.sent > 0
        if s.stop_reason is None and streaming and age > self.copts.limits.link_loss_s:
            s.halt(Stop(StopReason.LINK_LOST, f"no message for {age:.1f} s"))
        if s.stop_reason is not None and not s.resumable(s.stop_reason):
            raise SafetyStopError(f"stopped streaming: {s.stop_reason.text()}")
        super().check_link()

    def _hold_then_land(self) -> None:
        self.streamer.expect_offboard = False        # our own switch to HOLD is no takeover
        super()._hold_then_land()

    def _recover_safely(self) -> None:
        if self.streamer.stop_reason is None:
            self.streamer.expect_offboard = False
            super()._recover_safely()
            return
        self.streamer.stop()
        if self.relay is None:
            return
        self._say("companion: stream stopped; still routing the GCS link until the autopilot "
                  "disarms (Ctrl-C to quit)")
        try:
            while self.link.tel.armed and self.link.age_s() < self.opts.link_wait_s:
                time.sleep(0.1)
        except KeyboardInterrupt:
            self._say("companion: quit; the autopilot keeps control")

    def run_companion(self) -> CompanionResult:
        try:
            result = self.run()
        finally:
            if self.relay is not None:
                self.relay.close()
        s = self.streamer
        stop = s.last_stop.text() if s.last_stop is not None else ""
        routed = dict(self.router.counts)
        if self.relay is not None:
            routed.update({f"to_{k.value}": v for k, v in self.relay.forwarded.items()})
        return CompanionResult(result, stop, self.pilot.scale.hover,
                               self.pilot.scale.source.value, self.pilot.hover_estimate,
                               tuple(s.latency_ms), tuple(s.horizon_ms), routed, s.resumes,
                               s.clock_source, self.pilot.inner.describe())


__all__ = ["CompanionCommander", "CompanionOptions", "CompanionResult"]
