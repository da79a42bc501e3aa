"""The typed messages between the vehicle's owners (PX4's uORB topics, as frozen values).

    receiver   MAVLink in      -> Command | PositionSetpoint | AttitudeSetpoint | mission/param
    commander  Command         -> CommandResult, VehicleStatus (arming, nav state, failsafe)
    navigator  VehicleStatus   -> TrajectorySetpoint (takeoff, land, RTL, mission, hold)
    offboard   setpoints       -> TrajectorySetpoint | VehicleAttitudeSetpoint, OffboardStatus
    control    estimate + setpoint -> rotor command;  simulator: rotor command -> estimate
    streams    Snapshot        -> MAVLink out (per link mode and rate)

Every owner writes only its own state; what it wants sent goes into the shared ``Outbox`` as
``Out`` (a message for one link or all) or ``StreamAction`` (for a link's stream scheduler).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

from pymavlink.dialects.v20 import common as mav

from bridge.geo import Geo
from bridge.modes import FlightMode, LandedState
from flightcore.config import ControllerConfig
from flightcore.estimator import BaroSample, EstimatorStatus, GpsFix, ImuSample, MagSample
from flightcore.params import VehicleParams
from flightcore.stages import AttitudeTarget, PositionTarget
from sitl.battery import BatteryReport
from sitl.disturbances import RotorFailure
from sitl.sensors.params import SensorSuite

ZURICH = Geo(47.397742, 8.545594, 488.0)

TrajectorySetpoint = PositionTarget          # PX4 trajectory_setpoint
VehicleAttitudeSetpoint = AttitudeTarget     # PX4 vehicle_attitude_setpoint


@dataclass(frozen=True, slots=True)
class VehicleSetup:
    """What a vehicle is: ids, home, controller and airframe."""

    controller: ControllerConfig
    airframe: VehicleParams
    sysid: int = 1
    compid: int = 1
    home: Geo = ZURICH
    plant_hz: int = 1000
    plant: VehicleParams | None = None   # the simulated airframe if it differs from the model
    sensors: SensorSuite | None = None   # sensor models + estimator (None/ideal: true state)
    engine: str = "reference"            # plant + cascade: "fast" (compiled) or "reference"
    rotor_failures: tuple[RotorFailure, ...] = ()   # a scenario's: t_s after the first liftoff

    @property
    def plant_params(self) -> VehicleParams:
        return self.plant if self.plant is not None else self.airframe


class Out(NamedTuple):
    """A message to send: on ``link`` (index) or on every link when None."""

    msg: Any
    link: int | None = None


class StreamAction(NamedTuple):
    """Ask the stream scheduler of ``link`` to send ``msgid`` once (interval None), to set its
    interval [us] (0 = default, -1 = off), or (``query``) to report it in MESSAGE_INTERVAL."""

    link: int
    msgid: int
    interval_us: float | None = None
    query: bool = False


STATUSTEXT_CHUNK_BYTES = 50     # the text field of one STATUSTEXT
STATUSTEXT_MAX_BYTES = 200      # longer texts are cut (PX4: mavlink_log_s text[127])


class Outbox(list[Out | StreamAction]):
    """What the owners want sent, in order (drained by the runner or the lockstep driver)."""

    def send(self, msg: Any, link: int | None = None) -> None:
        self.append(Out(msg, link))

    _text_id = 0

    def statustext(self, severity: int, text: str) -> None:
        """STATUSTEXT to every link (``severity``: MAV_SEVERITY). A text longer than one
        message (50 bytes) goes out in chunks with a common ``id`` and ``chunk_seq`` 0, 1, ...
        as PX4's STATUSTEXT stream sends it; the last chunk is shorter than 50 bytes (an
        empty one when the text fills the chunks exactly), which ends it for the receiver."""
        data = text.encode()[:STATUSTEXT_MAX_BYTES]
        if len(data) <= STATUSTEXT_CHUNK_BYTES:
            self.append(Out(mav.MAVLink_statustext_message(severity, data)))
            return
        Outbox._text_id = Outbox._text_id % 0xFFFF + 1
        n = len(data) // STATUSTEXT_CHUNK_BYTES + 1
        for seq in range(n):
            chunk = data[seq * STATUSTEXT_CHUNK_BYTES:(seq + 1) * STATUSTEXT_CHUNK_BYTES]
            self.append(Out(mav.MAVLink_statustext_message(severity, chunk, Outbox._text_id,
                                                           seq)))

    def request_stream(self, link: int, msgid: int, interval_us: float | None) -> None:
        """A REQUEST_MESSAGE (interval None) or SET_MESSAGE_INTERVAL for ``link``."""
        self.append(StreamAction(link, msgid, interval_us))

    def query_stream(self, link: int, msgid: int) -> None:
        """A GET_MESSAGE_INTERVAL for ``link`` (answered with MESSAGE_INTERVAL)."""
        self.append(StreamAction(link, msgid, None, query=True))


class Command(NamedTuple):
    """A command normalised from COMMAND_LONG or COMMAND_INT (x/y already degrees)."""

    command: int
    params: tuple[float, float, float, float, float, float, float]
    frame: int | None                  # COMMAND_INT frame; None for COMMAND_LONG
    link: int

    def p(self, i: int) -> float | None:
        """Param ``i`` (1-based) or None when NaN/inf."""
        v = self.params[i - 1]
        return v if math.isfinite(v) else None


@dataclass(frozen=True, slots=True)
class CommandResult:
    """The answer to a Command (COMMAND_ACK.result, a MAV_RESULT)."""

    command: int
    result: int


@dataclass(frozen=True, slots=True)
class VehicleStatus:
    """The commander's published state (PX4 vehicle_status + vehicle_land_detected + home)."""

    armed: bool
    mode: FlightMode
    landed: LandedState
    ready: bool                        # the controller is designed: armable
    home_ned_m: tuple[float, float, float]
    failsafe: bool = False             # a failsafe action is active

    @property
    def on_ground(self) -> bool:
        return self.landed is LandedState.ON_GROUND


@dataclass(frozen=True, slots=True)
class OffboardStatus:
    """Liveness of the offboard setpoint stream (PX4 offboard_control_mode timeout)."""

    live: bool
    last_t_s: float                    # vehicle time of the last valid setpoint [s]


class SensorTelemetry(NamedTuple):
    """The sensor models' latest samples and the estimator's status (PX4 sensor_combined,
    sensor_baro, sensor_mag, sensor_gps, estimator_status); None: the suite has no such sensor
    or it has not sampled yet. ``estimator.pos_valid`` is the failsafe's "position invalid"
    input (EKF2_NOAID_TOUT without horizontal aiding)."""

    imu: ImuSample | None
    baro: BaroSample | None
    mag: MagSample | None
    gps: GpsFix | None
    estimator: EstimatorStatus


class Snapshot(NamedTuple):
    """Immutable vehicle state for the telemetry streams (one per attitude tick)."""

    t_s: float
    pos_ned_m: tuple[float, float, float]
    vel_ned_m_s: tuple[float, float, float]
    euler_rad: tuple[float, float, float]
    rate_frd_rad_s: tuple[float, float, float]
    q_ned_frd: tuple[float, float, float, float]
    armed: bool
    mode: FlightMode
    landed: LandedState
    ready: bool
    origin: Geo
    home_ned_m: tuple[float, float, float]
    target: PositionTarget | None
    target_t_s: float                  # vehicle time the target is for [s]
    att_target: AttitudeTarget
    thrust_norm: float
    battery_frac: float
    mission_seq: int
    mission_count: int
    mission_done: bool
    sysid: int
    compid: int
    sensors: SensorTelemetry | None = None   # None: ideal sensing (true state)
    battery: BatteryReport | None = None   # BATTERY_STATUS fields of the simulated pack
    battery_warning: int = 0           # bridge.failsafe.BatteryWarning (0 none .. 3 emergency)
    failsafe: bool = False             # a failsafe action flies (HEARTBEAT MAV_STATE_CRITICAL)
    fence_enabled: bool = False
    fence_breached: bool = False
    rotor_rad_s: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    rotor_max_rad_s: float = 1.0
    attitude_controlled: bool = True   # OFFBOARD with more than body rates (base_mode)
    motor_failed: int = 0              # the rotor the vehicle detected lost (SYS_STATUS motors)
