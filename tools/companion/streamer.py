"""The companion's fixed-rate loop: setpoint + predicted estimate -> SET_ATTITUDE_TARGET.

It is the fly commander's ``Streamer`` with another ``emit``: each tick runs the safety monitor
and ``bridge.companion.pilot.Pilot`` instead of sending the position setpoint. After a stop it
never sends again (the autopilot's own offboard-loss failsafe takes over), except where
``resume_when`` allows it after a takeover (``--listen``): once the autopilot has shown
another mode and a new setpoint stream has started since the stop, the stream resumes (PX4's
"stream first"); the script's own OFFBOARD request then puts the autopilot back on it. We
never switch the autopilot's mode ourselves, so a GCS that took over is never fought.
"""

from __future__ import annotations

import math
import sys
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import TextIO

from bridge.companion.estimate import (
    ClockMap,
    IntakeState,
    StampBias,
    TimesyncSample,
    stamp_bias,
    vehicle_clock,
)
from bridge.companion.pilot import Pilot
from bridge.companion.safety import SafetyInputs, SafetyLimits, Stop, StopReason, check
from flightcore.stages import PositionTarget
from tools.fly.link import Link
from tools.fly.plan import Setpoint
from tools.fly.px4 import Px4Mode
from tools.fly.runtime import Streamer

JERK_DT_S = 0.004                # central difference of the setpoint's acceleration [s]
CLOCK_WINDOW_S = 10.0            # TIMESYNC samples this recent map the vehicle clock
CLOCK_RTT_MAX_S = 0.05


class CompanionState:
    """Shared between the receiver thread (writes ``intake``) and the loop (reads it)."""

    def __init__(self) -> None:
        self.intake = IntakeState()
        self.clock = ClockMap()              # written with each estimate part
        self.takeover = ""                    # set by the relay
        self.lock = threading.Lock()


class AttitudeStreamer(Streamer):
    """Runs ``pilot`` at ``rate_hz`` and sends its SET_ATTITUDE_TARGET on ``link``."""

    def __init__(self, link: Link, rate_hz: float, pilot: Pilot, state: CompanionState,
                 limits: SafetyLimits, takeover: Callable[[], str] = lambda: "",
                 err: TextIO = sys.stderr,
                 gate: Callable[[float], bool] = lambda _now: True) -> None:
        super().__init__(link, rate_hz)
        self.gate = gate                     # False: no setpoint to fly now (nothing sent)
        self.pilot = pilot
        self.state = state
        self.limits = limits
        self.takeover = takeover
        self.err = err
        self.stop_reason: Stop | None = None
        self.expect_offboard = True          # cleared before we switch away ourselves
        self.in_control = False              # the autopilot has shown OFFBOARD
        self.latency_ms: list[float] = []    # estimate stamp -> our send [ms]
        self.horizon_ms: list[float] = []    # prediction horizon [ms]
        self.max_error_m = 0.0
        self.send_errors = 0
        self.on_stop: list[Callable[[Stop], None]] = []
        self.clock_source = ""               # where the vehicle clock came from (last tick)
        self._biases: deque[StampBias] = deque(maxlen=32)   # TIMESYNC vs the stamps
        self._sync_seen_s = -math.inf
        self.last_stop: Stop | None = None   # the latest stop, kept after a resume (reports)
        self.stopped_at = -math.inf          # our time of the current stop [s]
        self.resume_when: Callable[[float], bool] | None = None   # new stream since t [s]?
        self.on_resume: list[Callable[[], None]] = []
        self.resumes = 0
        self._out_seen = False               # the autopilot showed a non-OFFBOARD mode

    # -- the vehicle clock -------------------------------------------------------------------
    def clock(self, now: float) -> tuple[float, float]:
        """(vehicle clock - ours [s], one-way link delay [s]): the estimate stamps, corrected
        by the bias recent TIMESYNC round trips see in them (``estimate.vehicle_clock``)."""
        stamps = self.state.clock.offset_s()
        with self.link.tel.lock:
            recent = list(self.link.tel.clock[-32:])
        for c in recent:                 # round trips new since the last tick
            if c.t_s > self._sync_seen_s and math.isfinite(stamps):
                self._biases.append(stamp_bias(TimesyncSample(c.t_s, c.rtt_s, c.offset_s),
                                               stamps))
                self._sync_seen_s = c.t_s
        rtts = [c.rtt_s for c in recent if now - c.t_s < CLOCK_WINDOW_S
                and c.rtt_s < CLOCK_RTT_MAX_S]
        one_way = min(rtts) / 2.0 if rtts else 0.0
        vc = vehicle_clock(stamps, self._biases, one_way, now, CLOCK_WINDOW_S, CLOCK_RTT_MAX_S)
        self.clock_source = vc.source
        return vc.offset_s, vc.one_way_s

    # -- one tick ------------------------------------------------------------------------------
    def emit(self, now: float, sp: Setpoint) -> bool:
        if self.stop_reason is not None and not self._resume(now):
            return False
        intake = self.state.intake
        if not intake.ready or not self.gate(now):
            return False
        offset, one_way = self.clock(now)
        if not math.isfinite(offset):
            return False
        tel = self.link.tel
        mode_offboard = tel.mode is Px4Mode.OFFBOARD
        if self.expect_offboard and mode_offboard:
            self.in_control = True
        if not (self.in_control and tel.armed):
            # Our commands are not flown (not OFFBOARD yet, or disarmed): no integrator and
            # no thrust/mass estimate from them (on the ground the accelerometer would drive
            # the estimate to ever more thrust, launched at arming).
            self.pilot.reset()
        # the command acts when it reaches the vehicle: estimate and setpoint of that instant
        target = self._target(now + one_way, sp)
        t_apply = now + offset + one_way
        out = self.pilot.step(target, intake, t_apply)
        err = self._error_then(intake, offset)
        self.max_error_m = max(self.max_error_m, err)
        stop = check(SafetyInputs(now, intake.newest_rx_s(), tel.last_rx_s, err,
                                  self.in_control and self.expect_offboard, mode_offboard,
                                  self.takeover() if self.expect_offboard else ""),
                     self.limits)
        if stop is not None:
            self.halt(stop)
            return False
        c = out.cmd
        try:
            self.link.send("set_attitude_target_send", self.boot_ms(now) & 0xFFFFFFFF,
                           *self.link.target, c.type_mask, list(c.q_ned_frd),
                           *c.rate_frd_rad_s, c.thrust)
        except OSError:                  # e.g. ICMP unreachable from a dead peer: the link
            self.send_errors += 1        # monitor decides, the loop keeps running
            return False
        sent = time.monotonic()
        self.latency_ms.append((sent - (intake.t_s() - offset)) * 1000.0)
        self.horizon_ms.append(out.horizon_s * 1000.0)
        return True

    def _error_then(self, intake: IntakeState, offset_s: float) -> float:
        """Tracking error [m] at the position estimate's own time: the estimated position
        against the setpoint of that moment (a late estimate is no error)."""
        src, pos = self._source, intake.pos
        if src is None or pos is None:
            return math.nan
        return math.dist(pos.pos_ned_m, src(pos.t_s - offset_s).pos_ned_m)

    def halt(self, stop: Stop) -> None:
        """Stop sending (first reason wins) and tell the ``on_stop`` callbacks."""
        with self.state.lock:
            if self.stop_reason is not None:
                return
            self.stop_reason = self.last_stop = stop
            self.stopped_at = time.monotonic()
            self._out_seen = False
        for cb in self.on_stop:
            cb(stop)

    def resumable(self, stop: Stop | None) -> bool:
        """True for a stop ``resume_when`` may end: a takeover (the autopilot left OFFBOARD)."""
        return self.resume_when is not None and stop is not None and \
            stop.reason is StopReason.MODE_CHANGED

    def _resume(self, now: float) -> bool:
        """After a takeover: resume once the autopilot has shown another mode and a new
        setpoint stream started after the stop. The pilot starts afresh (no integrator from
        before) and waits for the autopilot to show OFFBOARD again before it is in control."""
        stop = self.stop_reason
        if not self.resumable(stop) or self.resume_when is None:
            return False
        self._out_seen |= self.link.tel.mode is not Px4Mode.OFFBOARD
        if not self._out_seen or not self.resume_when(self.stopped_at):
            return False
        with self.state.lock:
            if self.stop_reason is not stop:
                return False
            self.stop_reason = None
        self.in_control = False
        self.expect_offboard = True
        self.pilot.reset()
        self.resumes += 1
        for cb in self.on_resume:
            cb()
        return True

    def _target(self, t: float, sp: Setpoint) -> PositionTarget:
        """The setpoint of our time ``t`` [s] (``sp`` without a source) with jerk from its
        acceleration (central difference of the source)."""
        src = self._source
        jerk = (0.0, 0.0, 0.0)
        if src is not None:
            sp = src(t)
            a1 = src(t + JERK_DT_S).acc_ned_m_s2
            a0 = src(t - JERK_DT_S).acc_ned_m_s2
            jerk = tuple((b - a) / (2.0 * JERK_DT_S) for a, b in zip(a0, a1, strict=True))
        return PositionTarget(sp.pos_ned_m, sp.vel_ned_m_s, sp.acc_ned_m_s2, jerk, sp.yaw_rad,
                              sp.yaw_rate_rad_s)
