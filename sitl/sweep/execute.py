"""Where the chunks are flown: in this process, on an embedded LocalCluster, or on a cluster.

Dask (``pip install 'flightcore[sweep]'``) is imported only when a cluster is asked for. Each
chunk is one task whose key is derived from its content, and ``run_chunk`` is pure, so a task
lost with a dead worker is simply recomputed by the scheduler (no flight is lost or doubled).
Results are put back in (controller, flight) order afterwards, so the arrival order does not
matter.

With no worker left (all dead, none come back) Dask would wait forever; after ``worker_wait_s``
without a worker ``execute`` raises a FlightcoreError saying how many flights finished. That
includes a chunk that had finished on a worker that then died: its result lived there, so
fetching it waits for a recomputation (it blocked forever once, on a loaded machine, when the
worker died between the chunk's completion and the fetch).
"""

from __future__ import annotations

import contextlib
import logging
import time
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from flightcore.errors import FlightcoreError
from sitl.sweep.chunks import Chunk, FlightResult, run_chunk

OnDone = Callable[[int], None]          # called with the number of flights just finished
WAIT_FOR_WORKERS_S = 120.0
POLL_S = 1.0                            # how often a waiting sweep checks for workers [s]
RESULT_WAIT_S = 5.0                     # fetching a finished chunk's result from its worker [s]


def execute(chunks: Sequence[Chunk], *, workers: int, scheduler: str | None = None,
            on_done: OnDone | None = None,
            worker_wait_s: float = WAIT_FOR_WORKERS_S) -> list[FlightResult]:
    """Fly ``chunks``: in-process when ``workers == 0`` and no ``scheduler``, else on Dask.

    Parameters
    ----------
    workers : int
        Worker processes of the embedded LocalCluster (one thread each); 0 = no Dask.
    scheduler : str, optional
        Address of a running Dask scheduler (``tcp://HOST:PORT``); ``workers`` is then unused.
    on_done : callable, optional
        Progress callback, given the number of flights of each finished chunk.
    worker_wait_s : float
        Longest time [s] the cluster may have no worker (at the start, or after every
        worker died) before the sweep fails with FlightcoreError.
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
    with _client(distributed, scheduler, workers, worker_wait_s) as client:
        return _run_on(client, distributed, chunks, done, worker_wait_s)


def _run_on(client: Any, distributed: Any, chunks: Sequence[Chunk], done: OnDone,
            worker_wait_s: float) -> list[FlightResult]:
    from dask.base import tokenize

    futures = [client.submit(run_chunk, ch, key=f"flightcore-sweep-{ch.number}-{tokenize(ch)}",
                             pure=True) for ch in chunks]
    out: list[FlightResult] = []
    pending = set(futures)
    alone_since: float | None = None          # when the cluster was last seen without workers
    try:
        while pending:
            try:
                finished, pending = distributed.wait(pending, timeout=POLL_S,
                                                     return_when="FIRST_COMPLETED")
            except TimeoutError:
                finished = set()
            got = 0
            for f in finished:
                try:                           # a chunk's exception is raised here
                    res = f.result(timeout=RESULT_WAIT_S)
                except TimeoutError:
                    # finished, but its result was on a worker that has died since: the
                    # scheduler computes it again, so it is waited for again (with the rest)
                    pending.add(f)
                    continue
                got += 1
                out.extend(res)
                done(len(res))
            if got or client.scheduler_info().get("workers"):
                alone_since = None
                continue
            now = time.monotonic()
            alone_since = now if alone_since is None else alone_since
            if now - alone_since > worker_wait_s:
                total = sum(len(ch.flights) for ch in chunks)
                raise FlightcoreError(
                    f"the Dask cluster has had no worker for {worker_wait_s:.0f} s: "
                    f"{len(out)} of {total} flights finished, none written; start workers "
                    f"and run the sweep again (results do not depend on where they fly)")
    finally:
        client.cancel(futures)
    return out


@contextlib.contextmanager
def _client(distributed: Any, scheduler: str | None, workers: int, worker_wait_s: float
            ) -> Iterator[Any]:
    if scheduler is not None:
        try:
            client = distributed.Client(scheduler, timeout="15s")
        except (OSError, TimeoutError) as exc:
            raise FlightcoreError(f"cannot reach the Dask scheduler at {scheduler}: "
                                  f"{exc}") from None
        with client:
            try:
                client.wait_for_workers(1, timeout=worker_wait_s)
            except TimeoutError:
                raise FlightcoreError(f"the Dask scheduler at {scheduler} has no worker "
                                      f"after {worker_wait_s:.0f} s") from None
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
