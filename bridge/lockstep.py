"""Drive a ``Vehicle`` in lockstep without sockets (tests, offline tools).

Messages from the "GCS" are packed and re-parsed through pymavlink, so the vehicle sees exactly
what it would receive over UDP; what the vehicle sends is collected in ``received``.
"""

from __future__ import annotations

from typing import Any

from pymavlink.dialects.v20 import common as mav

from bridge.streams import BUILDERS, LinkKind, StreamTable
from bridge.vehicle import Out, StreamAction, Vehicle, VehicleSetup


class Lockstep:
    """A vehicle plus a fake GCS (sysid 255, compid 190 by default)."""

    def __init__(self, setup: VehicleSetup | None = None, *, controller: str = "default",
                 gcs_sysid: int = 255, gcs_compid: int = 190) -> None:
        from bridge.control import make_cascade
        from flightcore.config import load_controller
        from flightcore.params import load_vehicle
        if setup is None:
            setup = VehicleSetup(load_controller(controller), load_vehicle())
        self.vehicle = Vehicle(setup)
        self.vehicle.attach_cascade(make_cascade(setup.controller, setup.airframe, setup.engine))
        self.gcs = mav.MAVLink(None, srcSystem=gcs_sysid, srcComponent=gcs_compid)
        self.parser = mav.MAVLink(None, srcSystem=setup.sysid, srcComponent=setup.compid)
        self.parser.robust_parsing = True
        self.received: list[tuple[int | None, Any]] = []
        self.streams = [StreamTable(LinkKind.GCS), StreamTable(LinkKind.API)]

    def send(self, msg: Any, link: int = 1) -> None:
        """Deliver ``msg`` as if it arrived on ``link`` (0 GCS, 1 API)."""
        buf = msg.pack(self.gcs)
        self.gcs.seq = (self.gcs.seq + 1) % 256
        for m in self.parser.parse_buffer(bytes(buf)) or []:
            self.vehicle.handle(m, link)
        self._collect()

    def send_raw(self, data: bytes, link: int = 1) -> None:
        for m in self.parser.parse_buffer(data) or []:
            self.vehicle.handle(m, link)
        self._collect()

    def run(self, seconds: float) -> None:
        """Tick for ``seconds`` of simulated time."""
        v = self.vehicle
        n = round(seconds * v.config.attitude_hz)
        for _ in range(n):
            v.tick()
            if v.outbox:
                self._collect()

    def run_until(self, cond: Any, timeout_s: float) -> bool:
        """Tick until ``cond(vehicle)`` holds (checked every position period)."""
        v = self.vehicle
        step = 1.0 / v.config.position_hz
        t_end = v.t + timeout_s
        while v.t < t_end:
            if cond(v):
                return True
            self.run(step)
        return bool(cond(v))

    def _collect(self) -> None:
        v = self.vehicle
        for item in v.outbox:
            if isinstance(item, StreamAction):
                table = self.streams[item.link]
                if item.query:
                    self.received.append((item.link, table.interval_msg(item.msgid)))
                elif item.interval_us is None:
                    self.received.append((item.link, BUILDERS[item.msgid](v.snapshot)))
                else:
                    table.set_interval(item.msgid, item.interval_us)
                continue
            assert isinstance(item, Out)
            self.received.append((item.link, item.msg))
        v.outbox.clear()

    def messages(self, name: str) -> list[Any]:
        return [m for _, m in self.received if m.get_type() == name]

    def acks(self, command: int) -> list[int]:
        return [m.result for m in self.messages("COMMAND_ACK") if m.command == command]

    def command(self, command: int, *params: float, link: int = 1) -> int | None:
        """COMMAND_LONG to the vehicle; returns the ACK result (None if none came)."""
        ps = list(params) + [0.0] * (7 - len(params))
        before = len(self.acks(command))
        v = self.vehicle
        self.send(mav.MAVLink_command_long_message(v.setup.sysid, v.setup.compid, command, 0,
                                                   *ps), link)
        acks = self.acks(command)
        return acks[-1] if len(acks) > before else None

    def position_target(self, *, pos: tuple[float, float, float] = (0.0, 0.0, 0.0),
                        vel: tuple[float, float, float] = (0.0, 0.0, 0.0),
                        acc: tuple[float, float, float] = (0.0, 0.0, 0.0), yaw: float = 0.0,
                        yaw_rate: float = 0.0, type_mask: int = 0x0DF8, frame: int = 1) -> None:
        v = self.vehicle
        self.send(mav.MAVLink_set_position_target_local_ned_message(
            int(v.t * 1000), v.setup.sysid, v.setup.compid, frame, type_mask, *pos, *vel, *acc,
            yaw, yaw_rate))
