"""``FastPlant``: ``sitl.plant.Plant``'s interface over the compiled plant kernels.

Same constructor, attributes (x, omega, landed, status, params, limits, contact_accel_ned,
contact_rate_frd) and methods (step, specific_force_frd, accel_frd, rate_frd), same numbers
(RK4 only), plus ``advance(cmd, w, dt, n)``: n plant steps
with a held command in one compiled call (what a real-time loop runs between attitude ticks).
"""

from __future__ import annotations

from flightcore.errors import ConfigError
from flightcore.fast import njit
from flightcore.params import VehicleParams
from sitl.dynamics import NO_EXO, Rotors, State, rest_state
from sitl.fast.layout import ST_NAN, ST_OK, pack_plant
from sitl.fast.plant import plant_step_contact, specific_force_frd
from sitl.integrators import Integrator
from sitl.plant import ZERO3, ExitStatus, SafetyLimits, with_contact_accel, with_contact_rate

_STATUS = list(ExitStatus)


@njit
def advance_kernel(pp, x, omega, landed, cmd, w, dt, n, acc, rate):
    """Up to ``n`` plant steps with command ``cmd``; stops at the first failure.

    Returns (x, omega, landed, status code of the last step, steps run, and the ground's
    mean acceleration NED and rotation rate FRD over the last step; ``acc``/``rate`` in are
    the previous ones, kept by a NaN step as ``Plant.step`` keeps them).
    """
    st = ST_OK
    done = 0
    for _ in range(n):
        x, omega, landed, st, a, r = plant_step_contact(pp, x, omega, landed, cmd, w, dt)
        done += 1
        if st != ST_NAN:
            acc, rate = a, r
        if st != ST_OK:
            break
    return x, omega, landed, st, done, acc, rate


def _floats(values: tuple[float, ...]) -> tuple[float, ...]:
    return tuple(float(v) for v in values)


_WARM: list[bool] = []


def warm() -> None:
    """Compile (first-ever run) or load from the disk cache the plant kernels, once per
    process, so the first step of a real-time loop does not stall on it."""
    if _WARM:
        return
    import numpy as np

    from flightcore.fast import announce_compile
    from sitl.fast.layout import N_PP

    announce_compile("plant kernels", advance_kernel)
    pp, x, still = np.ones(N_PP), _floats(rest_state()), (0.0, 0.0, 0.0, 0.0)
    advance_kernel(pp, x, still, False, still, NO_EXO, 1e-3, 1, ZERO3, ZERO3)
    specific_force_frd(pp, x, still, False, NO_EXO)
    _WARM.append(True)


class FastPlant:
    """Motors + dynamics integrated with RK4, ground contact at down = 0 (see ``Plant``)."""

    def __init__(self, params: VehicleParams, x0: State | None = None,
                 omega0: Rotors = (0.0, 0.0, 0.0, 0.0), *,
                 integrator: Integrator = Integrator.RK4,
                 limits: SafetyLimits | None = None) -> None:
        if integrator is not Integrator.RK4:
            raise ConfigError("the compiled plant integrates with RK4 only")
        warm()
        self.params = params
        self.x: State = _floats(x0 if x0 is not None else rest_state())
        self.omega: Rotors = _floats(omega0)             # type: ignore[assignment]
        self.limits = limits or SafetyLimits()
        self.landed = self.x[4] >= 0.0
        self.status = ExitStatus.OK
        self.contact_accel_ned: tuple[float, float, float] = ZERO3   # as Plant's
        self.contact_rate_frd: tuple[float, float, float] = ZERO3
        self._dt = -1.0
        self._pp = None

    def _params_for(self, dt: float):
        if dt != self._dt:
            self._pp, self._dt = pack_plant(self.params, dt, self.limits), dt
        return self._pp

    def step(self, cmd: Rotors, w: tuple[float, ...], dt: float) -> ExitStatus:
        """Advance ``dt`` [s] with rotor speed commands ``cmd`` [rad/s] and exogenous ``w``."""
        return self.advance(cmd, w, dt, 1)[0]

    def advance(self, cmd: Rotors, w: tuple[float, ...], dt: float, n: int,
                ) -> tuple[ExitStatus, int]:
        """``n`` steps of ``dt`` [s] with a held command, stopping at the first failure.

        Returns the status (sticky, as ``Plant.status``) and the number of steps run.
        """
        x, omega, landed, code, done, acc, rate = advance_kernel(
            self._params_for(float(dt)), self.x, self.omega, self.landed, _floats(cmd),
            w if w is NO_EXO else _floats(w), float(dt), int(n), self.contact_accel_ned,
            self.contact_rate_frd)
        self.x, self.omega, self.landed = x, omega, landed
        self.contact_accel_ned, self.contact_rate_frd = acc, rate
        if code != ST_OK:
            self.status = _STATUS[code]
        return self.status, done

    def accel_frd(self, w: tuple[float, ...] = NO_EXO) -> tuple[float, float, float]:
        """What an accelerometer integrating over the last step reads (``Plant.accel_frd``)."""
        return with_contact_accel(self.x, self.specific_force_frd(w), self.contact_accel_ned)

    def rate_frd(self) -> tuple[float, float, float]:
        """What an ideal gyro reads now (``Plant.rate_frd``)."""
        return with_contact_rate(self.x, self.contact_rate_frd)

    def specific_force_frd(self, w: tuple[float, ...] = NO_EXO) -> tuple[float, float, float]:
        """What an ideal accelerometer reads now [m/s^2], FRD (``Plant.specific_force_frd``)."""
        pp = self._params_for(self._dt if self._dt > 0 else 1e-3)
        return specific_force_frd(pp, self.x, self.omega, self.landed,
                                  w if w is NO_EXO else _floats(w))
