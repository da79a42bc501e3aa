"""Seeded sampling of one flight's Scenario from a sweep spec.

Flight ``i`` of a sweep with seed ``S`` gets its own 63-bit seed ``flight_seed(S, i)``. That
one number fixes the flight: the parameter draws come from a child stream of it, and it is the
flight's wind seed (``Scenario.seed``). So a flight never depends on the other flights, on the
chunking, or on which process samples or flies it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from sitl.disturbances import AXES, Kind, Profile, RotorFailure, Shape, Turbulence
from sitl.scenario import Scenario
from sitl.sweep.spec import Occurrence, SameAs, SweepSpec


@dataclass(frozen=True, slots=True)
class Flight:
    """One sampled flight: its index in the sweep, its seed and the scenario it flies."""

    index: int
    seed: int
    base: str                      # the base scenario it was sampled from
    scenario: Scenario


def flight_seed(sweep_seed: int, index: int) -> int:
    """The 63-bit seed of flight ``index`` (fits a TOML integer and ``Scenario.seed``)."""
    hi, lo = np.random.SeedSequence([sweep_seed, index]).generate_state(2, np.uint32)
    return (int(hi) << 31) | (int(lo) >> 1)


def sample_flights(spec: SweepSpec) -> list[Flight]:
    """All ``spec.vehicles`` flights of the sweep, in index order."""
    return [sample_flight(spec, i) for i in range(spec.vehicles)]


def sample_flight(spec: SweepSpec, index: int) -> Flight:
    """Flight ``index`` of ``spec`` (the same on every machine for the same spec and seed)."""
    seed = flight_seed(spec.seed, index)
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(0,)))
    base = spec.scenarios[int(rng.integers(len(spec.scenarios)))]
    drawn = {k: d.draw(rng) for k, d in spec.uncertainty if not isinstance(d, SameAs)}
    factors = dict(base.uncertainty)
    for key, d in spec.uncertainty:
        factors[key] = drawn[d.key if isinstance(d, SameAs) else key]
    sc = replace(base, name=f"{spec.name}-{index}", seed=seed,
                 uncertainty=tuple(sorted((k, float(v)) for k, v in factors.items())))
    if spec.wind is not None:
        sc = _with_wind(sc, spec, rng)
    extra = [p for p in (_occurs(o, rng) for o in spec.disturbances) if p is not None]
    profiles = tuple(Profile(Kind(v["kind"]), AXES[v["axis"]], Shape(v["shape"]),
                             float(v["start_s"]), float(v["magnitude"]), float(v["duration_s"]))
                     for v in extra)
    failures = sc.rotor_failures
    if spec.rotor_failure is not None:          # replaces the base's (as wind and uncertainty)
        failures = ()
        v = _occurs(spec.rotor_failure, rng)
        if v is not None:
            failures = (*failures, RotorFailure(int(v["rotor"]), float(v["t_s"])))
    return Flight(index, seed, base.name, replace(sc, disturbances=(*sc.disturbances, *profiles),
                                       rotor_failures=failures))


def _with_wind(sc: Scenario, spec: SweepSpec, rng: np.random.Generator) -> Scenario:
    w = spec.wind
    assert w is not None
    mean = sc.wind_mean_ned_m_s
    if w.speed_m_s is not None:
        speed = float(w.speed_m_s.draw(rng))
        heading = math.radians(float(w.heading_deg.draw(rng))) if w.heading_deg else 0.0
        down = float(w.down_m_s.draw(rng)) if w.down_m_s else 0.0
        mean = (speed * math.cos(heading), speed * math.sin(heading), down)
    turb = Turbulence(w.turbulence.draw(rng)) if w.turbulence else sc.turbulence
    return replace(sc, wind_mean_ned_m_s=mean, turbulence=turb)


def _occurs(o: Occurrence, rng: np.random.Generator) -> dict[str, object] | None:
    """Draw an occurrence's fields (always, so later draws never shift) and whether it occurs."""
    happens = float(rng.random()) < o.probability
    values = {k: d.draw(rng) for k, d in o.fields}
    return values if happens else None
