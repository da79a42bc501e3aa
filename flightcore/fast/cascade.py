"""``FastCascade``: ``flightcore.cascade.Cascade``'s interface over the compiled kernels.

Same methods and attributes (position_step, attitude_step, set_attitude_target, reset,
redesign, memory, att_target, rotor_cmd, saturated), same numbers; each step is one compiled call
into ``flightcore.fast.kernels``. For a real-time loop that wants the GIL free while the
controller runs.
"""

from __future__ import annotations

import numpy as np

from flightcore.config import ControllerConfig
from flightcore.design import Gains, design
from flightcore.fast import kernels
from flightcore.fast.layout import (
    M_CASCADE_SAT,
    M_CMD,
    M_INT,
    M_SAT,
    N_TGT,
    est_tuple,
    memory_to_stage,
    new_memory,
    pack_controller,
    pack_target,
    set_attitude_target,
)
from flightcore.params import VehicleParams
from flightcore.stages import AttitudeTarget, Estimate, PositionMemory, PositionTarget

_WARM: list[bool] = []


def warm() -> None:
    """Compile (first-ever run) or load from the disk cache the kernels this class calls, once
    per process, so the first control step of a real-time loop does not stall on it."""
    if _WARM:
        return
    from flightcore.fast import announce_compile
    from flightcore.fast.layout import N_CP, N_EST

    announce_compile("controller kernels", kernels.position_step)
    cp, mem, tgt = np.zeros(N_CP), new_memory(), np.zeros(N_TGT)
    cp[:] = 1.0
    est = (0.0,) * N_EST
    kernels.position_step(cp, mem, tgt, est, 0.0, 0.01)
    kernels.attitude_step(cp, mem, est, 0.0)
    _WARM.append(True)


class FastCascade:
    """Position + attitude loops and mixer for one vehicle, compiled (see ``Cascade``).

    Parameters
    ----------
    config : ControllerConfig
        Which cascade and its weights; gains are designed here (python-control).
    model : VehicleParams
        The controller's vehicle model.
    """

    def __init__(self, config: ControllerConfig, model: VehicleParams) -> None:
        self.model = model
        self.gains: Gains = design(config, model)
        self._cp = pack_controller(self.gains, model)
        self._mem = new_memory()
        self._tgt = np.zeros(N_TGT)
        self._att: AttitudeTarget | None = None    # att_target until the memory changes
        warm()

    @property
    def config(self) -> ControllerConfig:
        return self.gains.config

    @property
    def memory(self) -> PositionMemory:
        return memory_to_stage(self._mem)[0]

    @property
    def att_target(self) -> AttitudeTarget:
        """The attitude target in the memory (only the position step, a bypass and a reset
        change it: kept between them, the snapshot reads it every attitude tick)."""
        if self._att is None:
            self._att = memory_to_stage(self._mem)[1]
        return self._att

    @property
    def rotor_cmd(self) -> tuple[float, float, float, float]:
        m = self._mem
        return (float(m[M_CMD]), float(m[M_CMD + 1]), float(m[M_CMD + 2]), float(m[M_CMD + 3]))

    @property
    def saturated(self) -> bool:
        return bool(self._mem[M_CASCADE_SAT])

    def redesign(self, config: ControllerConfig) -> None:
        """Swap in new weights/gains (raises ConfigError and keeps the old ones if invalid)."""
        gains = design(config, self.model)
        self.gains, self._cp = gains, pack_controller(gains, self.model)

    def reset(self) -> None:
        """Forget integrators and estimates (``Cascade.reset``)."""
        self._mem[:M_SAT + 1] = 0.0
        self._att = None

    def reset_integral(self) -> None:
        """Forget the position-error integral only (``Cascade.reset_integral``)."""
        self._mem[M_INT:M_INT + 3] = 0.0

    def position_step(self, target: PositionTarget, est: Estimate, t: float,
                      dt: float | None = None) -> AttitudeTarget:
        """One position-loop step at ``t`` [s]; ``dt`` [s] as ``Cascade.position_step``."""
        step = 1.0 / self.config.position_hz if dt is None else dt
        kernels.position_step(self._cp, self._mem, pack_target(target, self._tgt),
                              est_tuple(est), float(t), float(step))
        self._att = None
        return self.att_target

    def set_attitude_target(self, att: AttitudeTarget) -> None:
        """Bypass the position loop (offboard attitude / rate setpoints)."""
        set_attitude_target(self._mem, att)
        self._att = None

    def attitude_step(self, est: Estimate, t: float) -> tuple[float, float, float, float]:
        kernels.attitude_step(self._cp, self._mem, est_tuple(est), float(t))
        return self.rotor_cmd
