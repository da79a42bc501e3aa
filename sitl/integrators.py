"""Fixed-step integrators for a bound derivative ``deriv(x, u, w, du)`` over tuples of floats.

(``sitl.dynamics.make_derivative(params)`` gives one for the quadrotor.)

The input may vary over a step: the caller passes it at the step's start, middle and end
(``u0``, ``um``, ``u1``), as for the rotor speeds coming out of the motor model, plus its mean
rate ``du``.
"""

from __future__ import annotations

from collections.abc import Callable
from enum import Enum
from typing import Any

State = tuple[float, ...]
Deriv = Callable[..., State]


class Integrator(Enum):
    """Integration scheme of the plant."""

    RK4 = "rk4"
    EULER = "euler"


def rk4_step(f: Deriv, x: State, u0: Any, um: Any, u1: Any, du: Any, w: Any, dt: float,
             ) -> State:
    """One classical Runge-Kutta 4 step of length ``dt`` [s]."""
    # List comprehensions over zip are the fastest plain-Python form for 12 floats.
    h = 0.5 * dt
    k1 = f(x, u0, w, du)
    k2 = f([a + h * b for a, b in zip(x, k1)], um, w, du)  # noqa: B905
    k3 = f([a + h * b for a, b in zip(x, k2)], um, w, du)  # noqa: B905
    k4 = f([a + dt * b for a, b in zip(x, k3)], u1, w, du)  # noqa: B905
    s = dt / 6.0
    return tuple([a + s * (b1 + 2.0 * (b2 + b3) + b4)
                  for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4)])  # noqa: B905


def euler_step(f: Deriv, x: State, u0: Any, um: Any, u1: Any, du: Any, w: Any, dt: float,
               ) -> State:
    """One forward-Euler step of length ``dt`` [s] (input held at its start value)."""
    del um, u1
    k = f(x, u0, w, du)
    return tuple([a + dt * b for a, b in zip(x, k)])  # noqa: B905


STEPPERS: dict[Integrator, Callable[..., State]] = {
    Integrator.RK4: rk4_step,
    Integrator.EULER: euler_step,
}
