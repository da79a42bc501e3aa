"""Distributions a sweep spec draws from, and the domains they must stay inside.

A spec value is one of::

    1.05                                   # a constant (number or string)
    { uniform = [0.9, 1.1] }               # uniform on [low, high]
    { normal = [1.0, 0.03], clip = [0.9, 1.1] }   # normal (mean, sd), optionally clipped
    { choice = ["none", "light"] }         # one of the options, equally likely

Every draw is from the flight's own ``numpy.random.Generator``; a constant draws nothing, every
other distribution exactly one number, so the sampled values depend only on the seed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from flightcore.errors import ConfigError

Value = float | int | str


@dataclass(frozen=True, slots=True)
class Domain:
    """Values a parameter may take: a numeric interval, or a set of options."""

    what: str                                  # human text, e.g. "a factor > 0"
    low: float = -math.inf
    high: float = math.inf
    low_open: bool = False
    options: tuple[Value, ...] | None = None   # categorical when set

    def contains(self, v: Value) -> bool:
        if self.options is not None:
            return v in self.options and type(v) is type(self.options[0])
        if isinstance(v, bool) or not isinstance(v, int | float):
            return False
        above = v > self.low if self.low_open else v >= self.low
        return above and v <= self.high


REAL = Domain("a number")
NON_NEGATIVE = Domain("a number >= 0", low=0.0)
POSITIVE = Domain("a number > 0", low=0.0, low_open=True)
PROBABILITY = Domain("a probability in [0, 1]", low=0.0, high=1.0)


def options(*values: Value) -> Domain:
    return Domain("one of " + ", ".join(repr(v) for v in values), options=values)


@dataclass(frozen=True, slots=True)
class Const:
    value: Value

    def draw(self, rng: np.random.Generator) -> Value:
        return self.value


@dataclass(frozen=True, slots=True)
class Uniform:
    low: float
    high: float

    def draw(self, rng: np.random.Generator) -> float:
        return float(rng.uniform(self.low, self.high))


@dataclass(frozen=True, slots=True)
class Normal:
    mean: float
    sd: float
    clip: tuple[float, float] | None = None

    def draw(self, rng: np.random.Generator) -> float:
        v = float(rng.normal(self.mean, self.sd))
        return v if self.clip is None else min(max(v, self.clip[0]), self.clip[1])


@dataclass(frozen=True, slots=True)
class Choice:
    options: tuple[Value, ...]

    def draw(self, rng: np.random.Generator) -> Value:
        return self.options[int(rng.integers(len(self.options)))]


Dist = Const | Uniform | Normal | Choice


def outcomes_low(d: Dist) -> float:
    """The smallest value a numeric distribution can produce."""
    if isinstance(d, Const):
        return float(d.value)
    if isinstance(d, Uniform):
        return d.low
    if isinstance(d, Normal):
        return d.clip[0] if d.clip else -math.inf
    return min(float(o) for o in d.options)


def outcomes(d: Dist) -> tuple[Value, ...]:
    """The values a categorical distribution (constant or choice) can produce."""
    return d.options if isinstance(d, Choice) else (d.value,)      # type: ignore[union-attr]


def parse_dist(raw: Any, where: str, domain: Domain) -> Dist:
    """Parse one spec value into a distribution whose every outcome lies in ``domain``.

    Raises
    ------
    ConfigError
        Naming ``where`` (file and key) and what is wrong.
    """
    if not isinstance(raw, dict):
        if not domain.contains(raw):
            raise ConfigError(f"{where}: {raw!r} is not {domain.what}")
        return Const(float(raw) if domain.options is None else raw)
    if len(raw) != 1 and set(raw) != {"normal", "clip"}:
        raise ConfigError(f"{where}: expected one of uniform, normal (+ clip), choice; "
                          f"got keys {sorted(raw)}")
    kind = "normal" if "normal" in raw else next(iter(raw))
    parser = _PARSERS.get(kind)
    if parser is None:
        raise ConfigError(f"{where}: unknown distribution {kind!r} "
                          f"(have: {', '.join(_PARSERS)})")
    return parser(raw, where, domain)


def _pair(v: Any, where: str) -> tuple[float, float]:
    if (not isinstance(v, list) or len(v) != 2 or not all(
            isinstance(c, int | float) and not isinstance(c, bool) and math.isfinite(c)
            for c in v)):
        raise ConfigError(f"{where} must be a list of 2 finite numbers, got {v!r}")
    return float(v[0]), float(v[1])


def _numeric(where: str, domain: Domain) -> None:
    if domain.options is not None:
        raise ConfigError(f"{where}: must be {domain.what} (a constant or a choice)")


def _uniform(raw: dict[str, Any], where: str, domain: Domain) -> Dist:
    _numeric(where, domain)
    low, high = _pair(raw["uniform"], f"{where} uniform")
    if low > high:
        raise ConfigError(f"{where}: uniform needs low <= high, got [{low}, {high}]")
    if not (domain.contains(low) and domain.contains(high)):
        raise ConfigError(f"{where}: uniform [{low}, {high}] must lie in {domain.what}")
    return Uniform(low, high)


def _normal(raw: dict[str, Any], where: str, domain: Domain) -> Dist:
    _numeric(where, domain)
    mean, sd = _pair(raw["normal"], f"{where} normal")
    if sd < 0:
        raise ConfigError(f"{where}: normal needs sd >= 0, got {sd}")
    clip = _pair(raw["clip"], f"{where} clip") if "clip" in raw else None
    if clip is None and (domain.low > -math.inf or domain.high < math.inf):
        raise ConfigError(f"{where}: a normal here needs clip = [low, high] inside "
                          f"{domain.what}")
    if clip is not None and not (clip[0] <= clip[1] and domain.contains(clip[0])
                                 and domain.contains(clip[1])):
        raise ConfigError(f"{where}: clip {list(clip)} must be low <= high inside "
                          f"{domain.what}")
    return Normal(mean, sd, clip)


def _choice(raw: dict[str, Any], where: str, domain: Domain) -> Dist:
    opts = raw["choice"]
    if not isinstance(opts, list) or not opts:
        raise ConfigError(f"{where}: choice needs a non-empty list")
    bad = [o for o in opts if not domain.contains(o)]
    if bad:
        raise ConfigError(f"{where}: choice option(s) {bad!r} not {domain.what}")
    return Choice(tuple(float(o) if domain.options is None else o for o in opts))


_PARSERS = {"uniform": _uniform, "normal": _normal, "choice": _choice}
