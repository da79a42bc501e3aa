"""Motors: first-order lag from speed command to rotor speed, with speed limits.

Discretised exactly over a step (the lag is linear between limits), with the time constant
chosen per rotor by direction: ``motor_tau_up_s`` when speeding up, ``motor_tau_down_s`` when
slowing down.
"""

from __future__ import annotations

import math
from functools import lru_cache

from flightcore.params import VehicleParams
from sitl.dynamics import Rotors


@lru_cache(maxsize=64)
def _decay(tau_up: float, tau_down: float, dt: float) -> tuple[float, float]:
    return math.exp(-dt / tau_up), math.exp(-dt / tau_down)


def motor_step(omega: Rotors, cmd: Rotors, dt: float, params: VehicleParams) -> Rotors:
    """Rotor speeds after ``dt`` [s] with speed commands ``cmd`` [rad/s] (clamped to limits)."""
    lo, hi = params.omega_min_rad_s, params.omega_max_rad_s
    a_up, a_down = _decay(params.motor_tau_up_s, params.motor_tau_down_s, dt)
    out = []
    for w, c in zip(omega, cmd, strict=True):
        c = lo if c < lo else hi if c > hi else c
        a = a_up if c > w else a_down
        out.append(c + (w - c) * a)
    return (out[0], out[1], out[2], out[3])


def motor_half_and_full_step(omega: Rotors, cmd: Rotors, dt: float, params: VehicleParams,
                             ) -> tuple[Rotors, Rotors]:
    """Rotor speeds after ``dt/2`` and after ``dt`` [rad/s] (for an RK4 step), in one pass."""
    lo, hi = params.omega_min_rad_s, params.omega_max_rad_s
    h_up, h_down = _decay(params.motor_tau_up_s, params.motor_tau_down_s, 0.5 * dt)
    half, full = [], []
    for w, c in zip(omega, cmd, strict=True):
        c = lo if c < lo else hi if c > hi else c
        a = h_up if c > w else h_down
        half.append(c + (w - c) * a)
        full.append(c + (w - c) * a * a)
    return (half[0], half[1], half[2], half[3]), (full[0], full[1], full[2], full[3])
