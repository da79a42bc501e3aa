"""Where the chunks are flown: in this process, on an embedded LocalCluster, or on a cluster.

Dask (``pip install 'flightcore[sweep]'``) is imported only when a cluster is asked for. Each
chunk is one task whose key is derived from its content, and ``run_chunk`` is pure, so a task
lost with a dead worker is simply recomputed by the scheduler (no flight is lost or doubled).
Results are put back in (controller, flight) order afterwards, so the arrival order does not
matter.
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from flightcore.errors import FlightcoreError
from sitl.sweep.chunks import Chunk, FlightResult, run_chunk

OnDone = Callable[[int], None]          # called with the number of flights just finished
WAIT_FOR_WORKERS_S = 120.0


def execute(chunks: Sequence[Chunk], *, workers: int, scheduler: str | None = None,
            on_done: OnDone | None = None) -> list[FlightResult]:
    """Fly ``chunks``: in-process when ``workers == 0`` and no ``scheduler``, else on Dask.

    Parameters
    ----------
    workers : int
        Worker processes of the embedded LocalCluster (one thread each); 0 = no Dask.
    scheduler : str, optional
        Address of a running Dask scheduler (``tcp://HOST:PORT``); ``workers`` is then unused.
    on_done : callable, optional
        Progress callback, given the number of flights of each finished chunk.
    """
    done = on_done or (lambda n: None)
    if scheduler is None and workers == 0:
        out: list[FlightResult] = []
        for ch in chunks:
            res = run_chunk(ch)
            out.extend(res)
            done(len(res))
        return out
    distributed = _distributed()
    with _client(distributed, scheduler, workers) as client:
        return _run_on(client, distributed, chunks, done)


def _run_on(client: Any, distributed: Any, chunks: Sequence[Chunk], done: OnDone
            ) -> list[FlightResult]:
    from dask.base import tokenize

    futures = [client.submit(run_chunk, ch, key=f"flightcore-sweep-{ch.number}-{tokenize(ch)}",
                             pure=True) for ch in chunks]
    out: list[FlightResult] = []
    try:
        for _, res in distributed.as_completed(futures, with_results=True):
            out.extend(res)
            done(len(res))
    finally:
        client.cancel(futures)
    return out


@contextlib.contextmanager
def _client(distributed: Any, scheduler: str | None, workers: int) -> Iterator[Any]:
    if scheduler is not None:
        try:
            client = distributed.Client(scheduler, timeout="15s")
        except (OSError, TimeoutError) as exc:
            raise FlightcoreError(f"cannot reach the Dask scheduler at {scheduler}: "
                                  f"{exc}") from None
        with client:
            try:
                client.wait_for_workers(1, timeout=WAIT_FOR_WORKERS_S)
            except TimeoutError:
                raise FlightcoreError(f"the Dask scheduler at {scheduler} has no worker "
                                      f"after {WAIT_FOR_WORKERS_S:.0f} s") from None
            yield client
        return
    with distributed.LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                  dashboard_address=None, silence_logs=logging.ERROR
                                  ) as cluster, distributed.Client(cluster) as client:
        yield client


def _distributed() -> Any:
    try:
        import distributed
    except ImportError:
        raise FlightcoreError("running on Dask needs dask[distributed]: "
                              "pip install 'flightcore[sweep]' (or use --workers 0)") from None
    return distributed
