"""A boolean with hysteresis, as PX4's ``systemlib::Hysteresis`` (lib/hysteresis), pure.

``step(h, requested, now_s, from_true_s, from_false_s)`` returns the new ``Hyst``: the state
changes once the requested state has been held for ``from_true_s`` (true -> false) or
``from_false_s`` (false -> true) seconds; a request that flips back resets the timer.
"""

from __future__ import annotations

from typing import NamedTuple


class Hyst(NamedTuple):
    """Hysteresis memory: the current state, the requested one and when it was requested [s]."""

    state: bool
    requested: bool
    since_s: float = 0.0


def initial(state: bool) -> Hyst:
    return Hyst(state, state, 0.0)


def step(h: Hyst, requested: bool, now_s: float, from_true_s: float = 0.0,
         from_false_s: float = 0.0) -> Hyst:
    """PX4 ``Hysteresis::set_state_and_update`` then ``update``."""
    state, req, since = h
    if requested != state:
        if requested != req:
            req, since = requested, now_s
    else:
        req = state
    if req != state:
        held = now_s - since
        if held >= (from_true_s if state else from_false_s):
            state = req
    return Hyst(state, req, since)
