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
    w1, w2, w3, w4 = omega
    c1, c2, c3, c4 = (lo if c < lo else hi if c > hi else c for c in cmd)
    a1 = h_up if c1 > w1 else h_down
    a2 = h_up if c2 > w2 else h_down
    a3 = h_up if c3 > w3 else h_down
    a4 = h_up if c4 > w4 else h_down
    e1, e2, e3, e4 = (w1 - c1) * a1, (w2 - c2) * a2, (w3 - c3) * a3, (w4 - c4) * a4
    return ((c1 + e1, c2 + e2, c3 + e3, c4 + e4),
            (c1 + e1 * a1, c2 + e2 * a2, c3 + e3 * a3, c4 + e4 * a4))
