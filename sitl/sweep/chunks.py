"""Chunks of flights: the unit of work a sweep hands to a process or a Dask worker.

``run_chunk`` is a pure function of its ``Chunk`` (no clock, no global state in the results):
Dask may run it twice, on any worker, after a worker died, and get the same answer. Chunks are
cut from the flight list by ``chunk_size`` alone, never by the number of workers, so the same
spec and seed fly exactly the same batches everywhere.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

from flightcore.config import ControllerConfig
from flightcore.params import VehicleParams
from sitl.runner import Metrics
from sitl.scenario import Scenario
from sitl.sweep.sample import Flight

BatchRunner = Callable[..., list[Metrics]]
ENGINES = ("reference",)


@dataclass(frozen=True, slots=True)
class Chunk:
    """Flights flown by one controller in one task."""

    number: int                    # position in the sweep's chunk list
    controller: str
    config: ControllerConfig
    vehicle: VehicleParams
    engine: str
    flights: tuple[Flight, ...]


@dataclass(frozen=True, slots=True)
class FlightResult:
    """One flown flight: which flight, which controller, and its metrics."""

    index: int
    seed: int
    base: str
    controller: str
    scenario: Scenario
    metrics: Metrics


def run_batch_reference(scenarios: Sequence[Scenario], config: ControllerConfig,
                        vehicle: VehicleParams, *, engine: str = "reference") -> list[Metrics]:
    """The plain-Python path: ``sitl.runner.run`` on each scenario in turn."""
    from sitl.runner import run

    return [run(sc, config, vehicle).metrics for sc in scenarios]


def batch_runner(engine: str) -> BatchRunner:
    """The batch function flying ``engine`` (only the reference path in this version)."""
    runners = {"reference": run_batch_reference}
    if engine not in runners:
        from flightcore.errors import ConfigError

        raise ConfigError(f"unknown engine {engine!r} (have: {', '.join(runners)})")
    return runners[engine]


def make_chunks(flights: Sequence[Flight], controllers: Sequence[str],
                configs: dict[str, ControllerConfig], vehicle: VehicleParams, *,
                chunk_size: int, engine: str) -> list[Chunk]:
    """Cut ``flights`` x ``controllers`` into chunks of at most ``chunk_size`` flights."""
    chunks: list[Chunk] = []
    for c in controllers:
        for lo in range(0, len(flights), chunk_size):
            chunks.append(Chunk(len(chunks), c, configs[c], vehicle, engine,
                                tuple(flights[lo:lo + chunk_size])))
    return chunks


def run_chunk(chunk: Chunk) -> tuple[FlightResult, ...]:
    """Fly every flight of ``chunk`` (pure: the same chunk always gives the same results)."""
    metrics = batch_runner(chunk.engine)([f.scenario for f in chunk.flights], chunk.config,
                                         chunk.vehicle, engine=chunk.engine)
    return tuple(FlightResult(f.index, f.seed, f.base, chunk.controller, f.scenario, m)
                 for f, m in zip(chunk.flights, metrics, strict=True))
