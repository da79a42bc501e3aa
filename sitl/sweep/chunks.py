"""Chunks of flights: the unit of work a sweep hands to a process or a Dask worker.

``run_chunk`` is a pure function of its ``Chunk`` (no clock, no global state in the results):
Dask may run it twice, on any worker, after a worker died, and get the same answer. Chunks are
cut from the flight list by ``chunk_size`` alone, never by the number of workers, so the same
spec and seed fly exactly the same batches everywhere.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

from flightcore.config import ControllerConfig
from flightcore.params import VehicleParams
from sitl.results import Metrics
from sitl.scenario import Scenario
from sitl.sweep.sample import Flight


@dataclass(frozen=True, slots=True)
class Chunk:
    """Flights flown by one controller in one task."""

    number: int                    # position in the sweep's chunk list
    controller: str
    config: ControllerConfig
    vehicle: VehicleParams
    engine: str                    # sitl.runner.Engine value
    flights: tuple[Flight, ...]
    threads: int | None = None     # compiled-engine threads for this task (None: all cores)
    flight: str = "run"            # sitl.sweep.spec.FLIGHT_HOOKS


@dataclass(frozen=True, slots=True)
class FlightResult:
    """One flown flight: which flight, which controller, and its metrics."""

    index: int
    seed: int
    base: str
    controller: str
    scenario: Scenario
    metrics: Metrics
    recovery: Any = None           # sitl.sweep.recovery_hook.RecoveryPair (flight "recovery")


def make_chunks(flights: Sequence[Flight], controllers: Sequence[str],
                configs: dict[str, ControllerConfig], vehicle: VehicleParams, *,
                chunk_size: int, engine: str, threads: int | None = None,
                flight: str = "run") -> list[Chunk]:
    """Cut ``flights`` x ``controllers`` into chunks of at most ``chunk_size`` flights."""
    chunks: list[Chunk] = []
    for c in controllers:
        for lo in range(0, len(flights), chunk_size):
            chunks.append(Chunk(len(chunks), c, configs[c], vehicle, engine,
                                tuple(flights[lo:lo + chunk_size]), threads, flight))
    return chunks


def run_chunk(chunk: Chunk) -> tuple[FlightResult, ...]:
    """Fly every flight of ``chunk`` (pure: the same chunk always gives the same results).

    The batch keeps each flight's position-rate log (208 B per position tick, ~1 MB for a
    50 s flight, freed with the chunk) so that the metrics are computed from it exactly as
    ``flightcore sim`` computes them: a flight's scenario file replays it bit for bit.
    """
    from sitl.batch import run_batch_logs

    if chunk.flight == "recovery":
        from sitl.sweep.recovery_hook import fly_recovery
        out = []
        for f in chunk.flights:
            m, pair = fly_recovery(f, chunk.config, chunk.vehicle)
            out.append(FlightResult(f.index, f.seed, f.base, chunk.controller, f.scenario, m,
                                    pair))
        return tuple(out)
    with _threads(chunk.threads):
        runs = run_batch_logs([f.scenario for f in chunk.flights], chunk.config, chunk.vehicle,
                              engine=chunk.engine)
    return tuple(FlightResult(f.index, f.seed, f.base, chunk.controller, f.scenario, r.metrics)
                 for f, r in zip(chunk.flights, runs, strict=True))


@contextlib.contextmanager
def _threads(n: int | None) -> Iterator[None]:
    """Run the compiled engine on ``n`` threads in this thread (numba's setting is per thread):
    a Dask worker flies one chunk per thread, not one chunk on every core."""
    from flightcore.fast import available

    if n is None or not available():
        yield
        return
    import numba

    before = numba.get_num_threads()
    numba.set_num_threads(min(n, numba.config.NUMBA_NUM_THREADS))
    try:
        yield
    finally:
        numba.set_num_threads(before)
