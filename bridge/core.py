"""The wiring of one vehicle: its owners, each created once by ``bridge.vehicle.Vehicle``.

The receiver (``bridge.handlers``) and the command table (``bridge.commands``) act on a
``Core``: they read any owner's published state and call the owner whose state a message
concerns, which alone changes it.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass

from bridge.commander import Commander
from bridge.control import Control
from bridge.geo import Geo, to_geo
from bridge.mission import MissionProtocol
from bridge.navigator import Navigator
from bridge.offboard import OffboardInput
from bridge.paramproto import Parameters
from bridge.simulator import SimulatorPort
from bridge.topics import Outbox, VehicleSetup
from flightcore.stages import Estimate


@dataclass(slots=True)
class Core:
    """The owners of one vehicle and the shared outbox, counters and clock."""

    setup: VehicleSetup
    outbox: Outbox
    stats: Counter[str]
    clock: Callable[[], float]
    parameters: Parameters
    commander: Commander
    navigator: Navigator
    offboard: OffboardInput
    mission: MissionProtocol
    sim: SimulatorPort
    control: Control
    rx_t_s: float = 0.0          # arrival time of the message being handled [s]

    @property
    def t(self) -> float:
        return self.clock()

    @property
    def est(self) -> Estimate:
        return self.sim.est

    def param(self, name: str) -> float:
        return self.parameters.params.get(name)

    def offboard_live(self) -> bool:
        return self.offboard.live(self.clock(), self.param("COM_OF_LOSS_T"))

    def home_geo(self) -> Geo:
        return to_geo(self.setup.home, self.commander.home_ned)
