"""Disturbances as data: force/torque profiles, wind with Dryden-type turbulence, rotor failures.

Everything here is evaluated by the runner once per plant step and handed to the plant as the
exogenous input ``w`` (see ``sitl.dynamics``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

import numpy as np

from flightcore.errors import ConfigError


class Shape(Enum):
    """Time profile of a force/torque disturbance."""

    PULSE = "pulse"    # magnitude for duration_s from start_s
    STEP = "step"      # magnitude from start_s on
    RAMP = "ramp"      # 0 -> magnitude over duration_s from start_s, then held


class Kind(Enum):
    FORCE = "force"    # NED world frame [N]
    TORQUE = "torque"  # FRD body frame [N m]


AXES = {"x": 0, "y": 1, "z": 2}


@dataclass(frozen=True, slots=True)
class Profile:
    """One disturbance on one axis: ``kind`` force (NED, N) or torque (FRD, N m)."""

    kind: Kind
    axis: int
    shape: Shape
    start_s: float
    magnitude: float
    duration_s: float = 0.0

    def value(self, t: float) -> float:
        dt = t - self.start_s
        if dt < 0.0:
            return 0.0
        if self.shape is Shape.STEP:
            return self.magnitude
        if self.shape is Shape.PULSE:
            return self.magnitude if dt < self.duration_s else 0.0
        return self.magnitude * min(1.0, dt / self.duration_s) if self.duration_s > 0 else \
            self.magnitude

    @classmethod
    def from_mapping(cls, d: dict, where: str) -> Profile:
        try:
            kind = Kind(d.get("kind", "force"))
            shape = Shape(d["shape"])
            axis = AXES[d["axis"]]
            start, mag = float(d["start_s"]), float(d["magnitude"])
            dur = float(d.get("duration_s", 0.0))
        except KeyError as exc:
            raise ConfigError(f"{where}: missing or invalid key {exc}") from None
        except (ValueError, TypeError) as exc:
            raise ConfigError(f"{where}: {exc}") from None
        unknown = set(d) - {"kind", "shape", "axis", "start_s", "magnitude", "duration_s"}
        if unknown:
            raise ConfigError(f"{where}: unknown key(s): {', '.join(sorted(unknown))}")
        if not all(math.isfinite(v) for v in (start, mag, dur)) or dur < 0:
            raise ConfigError(f"{where}: values must be finite, duration_s >= 0")
        if shape is Shape.PULSE and dur <= 0:
            raise ConfigError(f"{where}: a pulse needs duration_s > 0")
        return cls(kind, axis, shape, start, mag, dur)


class Turbulence(Enum):
    """Turbulence intensity (MIL-F-8785C low-altitude sigma at 6 m/s wind at 6 m: ~light)."""

    NONE = "none"
    LIGHT = "light"
    MODERATE = "moderate"


_SIGMA_M_S = {Turbulence.NONE: 0.0, Turbulence.LIGHT: 0.5, Turbulence.MODERATE: 1.5}


@dataclass(slots=True)
class Wind:
    """Mean wind plus first-order Dryden-form turbulence on each NED axis.

    Each gust component is a Gauss-Markov process with standard deviation ``sigma`` [m/s] and
    correlation time L/V (length scale ``length_m``, airspeed ~ mean wind, >= 1 m/s), discretised
    exactly at the plant step, drawn from the seeded ``rng``. (The full Dryden lateral/vertical
    spectra are second order; the longitudinal form is used on all three axes.)
    """

    mean_ned_m_s: tuple[float, float, float]
    turbulence: Turbulence
    rng: np.random.Generator
    length_m: float = 30.0
    _gust: list[float] | None = None

    def sample(self, dt: float) -> tuple[float, float, float]:
        sigma = _SIGMA_M_S[self.turbulence]
        m = self.mean_ned_m_s
        if sigma == 0.0:
            return m
        speed = max(1.0, math.sqrt(m[0] ** 2 + m[1] ** 2 + m[2] ** 2))
        a = math.exp(-dt * speed / self.length_m)
        if self._gust is None:
            self._gust = list(self.rng.normal(0.0, sigma, 3))
        noise = self.rng.normal(0.0, sigma * math.sqrt(1.0 - a * a), 3)
        self._gust = [a * g + n for g, n in zip(self._gust, noise, strict=True)]
        return (m[0] + self._gust[0], m[1] + self._gust[1], m[2] + self._gust[2])


@dataclass(frozen=True, slots=True)
class RotorFailure:
    """Rotor ``rotor`` (1..4) loses all effectiveness at ``t_s``."""

    rotor: int
    t_s: float


def exogenous(t: float, profiles: tuple[Profile, ...], wind_ned: tuple[float, float, float],
              failures: tuple[RotorFailure, ...]) -> tuple[float, ...]:
    """The plant's exogenous input at time ``t`` (see ``sitl.dynamics``)."""
    w = [0.0] * 6
    for p in profiles:
        w[p.axis + (0 if p.kind is Kind.FORCE else 3)] += p.value(t)
    eff = [1.0, 1.0, 1.0, 1.0]
    for f in failures:
        if t >= f.t_s:
            eff[f.rotor - 1] = 0.0
    return (*w, *wind_ned, *eff)
