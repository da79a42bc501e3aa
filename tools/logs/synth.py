"""Write tlogs with pymavlink: a record writer and a synthetic PX4 flight with a known error.

Used by the tests and the benchmark; the flight has setpoints (POSITION_TARGET_LOCAL_NED,
ATTITUDE_TARGET) and an actual state (LOCAL_POSITION_NED, ATTITUDE) that differs from them by
an injected error, so a tracking-error computation can be checked against the truth.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from enum import IntEnum
from pathlib import Path
from types import TracebackType
from typing import Any, BinaryIO

import numpy as np

from bridge.modenames import px4_custom_mode

MAV_MODE_FLAG_SAFETY_ARMED = 128
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
POS_TARGET_MASK = 64 | 128 | 256 | 2048   # accelerations and yaw rate ignored


class Protocol(IntEnum):
    """Frame format to write."""

    V1 = 1
    V2 = 2
    V2_SIGNED = 3


class TlogWriter:
    """Append pymavlink-packed messages to a tlog as ``>Q`` µs timestamp + frame.

    Parameters
    ----------
    path : Path
        File to create.
    protocol : Protocol
        Default frame format.
    signing_key : bytes
        32-byte key for ``Protocol.V2_SIGNED``.
    """

    def __init__(self, path: Path, protocol: Protocol = Protocol.V2,
                 signing_key: bytes = bytes(range(32))) -> None:
        from pymavlink.dialects.v20 import ardupilotmega as mavlink2

        self._mod = mavlink2
        self._f: BinaryIO = Path(path).open("wb")  # noqa: SIM115 (closed by close/__exit__)
        self.protocol = protocol
        self.key = signing_key
        self._links: dict[tuple[int, int], Any] = {}

    def link(self, sysid: int, compid: int) -> Any:
        """The pymavlink ``MAVLink`` packer of one source (its own sequence numbers)."""
        key = (sysid, compid)
        if key not in self._links:
            mav = self._mod.MAVLink(None, srcSystem=sysid, srcComponent=compid)
            self._links[key] = mav
        return self._links[key]

    def write(self, t_us: int, sysid: int, compid: int, name: str, *,
              protocol: Protocol | None = None, skip: bool = False, **fields: Any) -> bytes:
        """Pack message ``name`` from (sysid, compid) and write it at time ``t_us``.

        With ``skip`` the message is packed (its sequence number is used) but not written, to
        simulate link loss. Returns the frame bytes.
        """
        mav = self.link(sysid, compid)
        proto = self.protocol if protocol is None else protocol
        signed = proto is Protocol.V2_SIGNED
        mav.signing.secret_key = self.key if signed else None
        mav.signing.sign_outgoing = signed
        if signed:
            mav.signing.timestamp = max(mav.signing.timestamp, t_us // 10 - 1420070400_00000)
        msg = getattr(self._mod, f"MAVLink_{name.lower()}_message")(**fields)
        frame = msg.pack(mav, force_mavlink1=proto is Protocol.V1)
        mav.seq = (mav.seq + 1) % 256
        if not skip:
            self.raw(t_us, frame)
        return bytes(frame)

    def raw(self, t_us: int, payload: bytes) -> None:
        """Write a timestamp and arbitrary bytes (for corruption tests)."""
        self._f.write(struct.pack(">Q", t_us) + payload)

    def close(self) -> None:
        """Close the file."""
        self._f.close()

    def __enter__(self) -> TlogWriter:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


@dataclass(frozen=True)
class Segment:
    """One flight phase of the synthetic flight.

    Attributes
    ----------
    start_s, end_s : float
        Phase limits in seconds from the start of the log.
    mode : str
        PX4 mode name (see :mod:`tools.logs.modes`).
    armed : bool
        Vehicle armed during the phase.
    bias_m : tuple of float
        Constant position error (north, east, down) injected in metres.
    """

    start_s: float
    end_s: float
    mode: str
    armed: bool
    bias_m: tuple[float, float, float]


DEFAULT_SEGMENTS: tuple[Segment, ...] = (
    Segment(0.0, 2.0, "POSCTL", False, (0.0, 0.0, 0.0)),
    Segment(2.0, 6.0, "AUTO.TAKEOFF", True, (0.05, -0.02, 0.10)),
    Segment(6.0, 16.0, "OFFBOARD", True, (0.02, 0.03, -0.01)),
    Segment(16.0, 20.0, "AUTO.LAND", True, (-0.04, 0.0, 0.08)),
    Segment(20.0, 22.0, "AUTO.LAND", False, (0.0, 0.0, 0.0)),
)


@dataclass(frozen=True)
class FlightTruth:
    """What the synthetic flight injected, sampled where LOCAL_POSITION_NED / ATTITUDE are.

    Attributes
    ----------
    t0_us : int
        Log time of the first record, µs since the epoch.
    pos_t_s : numpy.ndarray
        Boot time of each LOCAL_POSITION_NED, seconds.
    pos_error : numpy.ndarray, shape (n, 3)
        Injected actual-minus-setpoint position error, metres.
    att_t_s : numpy.ndarray
        Boot time of each ATTITUDE, seconds.
    att_error : numpy.ndarray, shape (m, 3)
        Injected roll/pitch/yaw error, radians.
    segments : tuple of Segment
    messages : int
        Messages written.
    """

    t0_us: int
    pos_t_s: np.ndarray
    pos_error: np.ndarray
    att_t_s: np.ndarray
    att_error: np.ndarray
    segments: tuple[Segment, ...]
    messages: int


def _setpoint(t: float) -> tuple[np.ndarray, np.ndarray]:
    """A smooth circle at 2 m altitude: position and velocity (NED)."""
    w = 2 * math.pi * 0.1
    p = np.array([2.0 * math.cos(w * t), 2.0 * math.sin(w * t), -2.0 + 0.1 * math.sin(w * t)])
    v = np.array([-2.0 * w * math.sin(w * t), 2.0 * w * math.cos(w * t),
                  0.1 * w * math.cos(w * t)])
    return p, v


def _pos_error(t: float, seg: Segment) -> np.ndarray:
    ripple = 0.02 * np.sin(2 * math.pi * 0.7 * t + np.array([0.0, 1.0, 2.0]))
    return np.asarray(seg.bias_m) + ripple


def _att_setpoint(t: float) -> np.ndarray:
    return np.array([0.1 * math.sin(0.5 * t), 0.08 * math.cos(0.4 * t), 0.3 * math.sin(0.1 * t)])


def _att_error(t: float) -> np.ndarray:
    return np.array([0.01, -0.02, 0.03]) * np.sin(2 * math.pi * 0.3 * t + np.array([0, 1, 2]))


def euler_to_quat(roll: float, pitch: float, yaw: float) -> list[float]:
    """ZYX Euler angles (rad) to quaternion ``[w, x, y, z]``."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return [cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy]


def write_synthetic_flight(path: Path, *, protocol: Protocol = Protocol.V2,
                           segments: tuple[Segment, ...] = DEFAULT_SEGMENTS,
                           t0_us: int = 1_700_000_000_000_000, sysid: int = 1,
                           rate_scale: float = 1.0) -> FlightTruth:
    """Write a PX4-like flight: heartbeats with modes, setpoints, state with a known error.

    Rates (× ``rate_scale``): ATTITUDE 100 Hz, ATTITUDE_TARGET 50 Hz, LOCAL_POSITION_NED 30 Hz,
    POSITION_TARGET_LOCAL_NED 50 Hz, HEARTBEAT 1 Hz (vehicle and a GCS); plus STATUSTEXT on
    arming and PARAM_VALUE at the start.
    """
    end = segments[-1].end_s
    streams = (("hb", 1.0), ("att", 100.0 * rate_scale), ("att_sp", 50.0 * rate_scale),
               ("pos", 30.0 * rate_scale), ("pos_sp", 50.0 * rate_scale), ("gcs", 1.0))
    phase = {"hb": 0.0, "att": 0.0013, "att_sp": 0.0071, "pos": 0.0029, "pos_sp": 0.0113,
             "gcs": 0.5}
    events = sorted((k / rate + phase[name], name) for name, rate in streams
                    for k in range(int(end * rate)) if k / rate + phase[name] < end)
    pos_t: list[float] = []
    pos_e: list[np.ndarray] = []
    att_t: list[float] = []
    att_e: list[np.ndarray] = []
    n = 0
    armed_prev = False
    with TlogWriter(path, protocol) as w:
        for name, value in (("MPC_XY_P", 0.95), ("MPC_Z_P", 1.0), ("COM_OF_LOSS_T", 1.0)):
            w.write(t0_us, sysid, 1, "PARAM_VALUE", param_id=name.encode(),
                    param_value=value, param_type=9, param_count=3, param_index=n)
            n += 1
        for t, kind in events:
            seg = next(s for s in segments if s.start_s <= t < s.end_s)
            tus = t0_us + round(t * 1e6)
            boot_ms = round(t * 1000) + 10_000
            tb = (boot_ms - 10_000) / 1000.0
            if kind == "hb":
                base = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (
                    MAV_MODE_FLAG_SAFETY_ARMED if seg.armed else 0)
                w.write(tus, sysid, 1, "HEARTBEAT", type=2, autopilot=12, base_mode=base,
                        custom_mode=px4_custom_mode(seg.mode), system_status=4,
                        mavlink_version=3)
                if seg.armed != armed_prev:
                    w.write(tus, sysid, 1, "STATUSTEXT", severity=6,
                            text=b"Armed by external command" if seg.armed else b"Disarmed")
                    armed_prev = seg.armed
                    n += 1
            elif kind == "gcs":
                w.write(tus, 255, 190, "HEARTBEAT", type=6, autopilot=8, base_mode=0,
                        custom_mode=0, system_status=0, mavlink_version=3)
            elif kind in ("pos", "pos_sp"):
                p, v = _setpoint(tb)
                if kind == "pos":
                    e = _pos_error(tb, seg)
                    dt = 1e-4
                    ve = (_pos_error(tb + dt, seg) - _pos_error(tb - dt, seg)) / (2 * dt)
                    pa, va = p + e, v + ve
                    w.write(tus, sysid, 1, "LOCAL_POSITION_NED", time_boot_ms=boot_ms,
                            x=pa[0], y=pa[1], z=pa[2], vx=va[0], vy=va[1], vz=va[2])
                    pos_t.append(tb)
                    pos_e.append(np.array([np.float32(pa[i]) - np.float32(p[i])
                                           for i in range(3)], dtype=np.float64))
                else:
                    w.write(tus, sysid, 1, "POSITION_TARGET_LOCAL_NED", time_boot_ms=boot_ms,
                            coordinate_frame=1, type_mask=POS_TARGET_MASK, x=p[0], y=p[1],
                            z=p[2], vx=v[0], vy=v[1], vz=v[2], afx=0, afy=0, afz=0, yaw=0,
                            yaw_rate=0)
            else:
                sp = _att_setpoint(tb)
                if kind == "att":
                    e = _att_error(tb)
                    a = sp + e
                    w.write(tus, sysid, 1, "ATTITUDE", time_boot_ms=boot_ms, roll=a[0],
                            pitch=a[1], yaw=a[2], rollspeed=0, pitchspeed=0, yawspeed=0)
                    att_t.append(tb)
                    att_e.append(e)
                else:
                    w.write(tus, sysid, 1, "ATTITUDE_TARGET", time_boot_ms=boot_ms,
                            type_mask=7, q=euler_to_quat(*sp), body_roll_rate=0,
                            body_pitch_rate=0, body_yaw_rate=0, thrust=0.5)
            n += 1
    return FlightTruth(t0_us=t0_us, pos_t_s=np.array(pos_t), pos_error=np.array(pos_e),
                       att_t_s=np.array(att_t), att_error=np.array(att_e),
                       segments=segments, messages=n)
