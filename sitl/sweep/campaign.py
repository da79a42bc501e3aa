"""One sweep end to end, without files: spec -> flights -> chunks -> results (sorted)."""

from __future__ import annotations

import time
from dataclasses import dataclass

from flightcore.config import load_controller
from flightcore.params import VehicleParams, load_vehicle
from sitl.runner import resolve_engine
from sitl.sweep.aggregate import sort_results
from sitl.sweep.chunks import FlightResult, make_chunks
from sitl.sweep.execute import WAIT_FOR_WORKERS_S, OnDone, execute
from sitl.sweep.sample import sample_flights
from sitl.sweep.spec import SweepSpec


@dataclass(frozen=True, slots=True)
class SweepRun:
    """The flown sweep: results in (controller, flight) order and the wall time [s]."""

    spec: SweepSpec
    results: tuple[FlightResult, ...]
    wall_s: float
    chunks: int


def run_sweep(spec: SweepSpec, *, workers: int, scheduler: str | None = None,
              engine: str = "fast", vehicle: VehicleParams | None = None,
              on_done: OnDone | None = None,
              worker_wait_s: float = WAIT_FOR_WORKERS_S) -> SweepRun:
    """Sample and fly every flight of ``spec`` with each of its controllers.

    ``vehicle`` defaults to the shipped airframe, the one ``flightcore sim`` flies, so that a
    flight's scenario file replays it exactly. In this process (``workers == 0``, no
    scheduler) the compiled engine flies each chunk on every core; on Dask each task gets one
    thread, the workers being the parallelism.
    """
    resolve_engine(engine)                       # a bad name fails here, not on a worker
    configs = {c: load_controller(c) for c in spec.controllers}
    in_process = scheduler is None and workers == 0
    chunks = make_chunks(sample_flights(spec), spec.controllers, configs,
                         vehicle or load_vehicle(), chunk_size=spec.chunk_size, engine=engine,
                         threads=None if in_process else 1, flight=spec.flight)
    t0 = time.perf_counter()
    results = execute(chunks, workers=workers, scheduler=scheduler, on_done=on_done,
                      worker_wait_s=worker_wait_s)
    wall = time.perf_counter() - t0
    return SweepRun(spec, tuple(sort_results(results, spec.controllers)), wall, len(chunks))
