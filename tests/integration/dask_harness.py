"""A real Dask cluster on loopback for tests: ``dask scheduler`` + ``dask worker`` processes."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from tests.ports import free_port

STARTUP_TIMEOUT_S = 180.0


@dataclass
class LoopbackCluster:
    address: str
    scheduler: subprocess.Popen[bytes]
    workers: list[subprocess.Popen[bytes]]

    def kill_worker(self, i: int) -> None:
        """SIGKILL worker ``i`` (no nanny: the worker process itself), as a crash would."""
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.workers[i].pid, signal.SIGKILL)
        self.workers[i].wait(timeout=30)


def _dask() -> str:
    exe = Path(sys.executable).with_name("dask")
    assert exe.exists(), "the dask CLI is missing: pip install -e '.[test]'"
    return str(exe)


@contextlib.contextmanager
def loopback_cluster(n_workers: int, logs: Path) -> Iterator[LoopbackCluster]:
    """Start a scheduler and ``n_workers`` one-thread workers on 127.0.0.1; stop them after."""
    from distributed import Client

    logs.mkdir(parents=True, exist_ok=True)
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    procs: list[subprocess.Popen[bytes]] = []

    def start(args: list[str], log: str) -> subprocess.Popen[bytes]:
        with open(logs / log, "wb") as fh:
            p = subprocess.Popen([_dask(), *args], stdout=fh, stderr=subprocess.STDOUT,
                                 stdin=subprocess.DEVNULL, start_new_session=True)
        procs.append(p)
        return p

    try:
        sched = start(["scheduler", "--host", "127.0.0.1", "--port", str(port),
                       "--no-dashboard"], "scheduler.log")
        workers = [start(["worker", address, "--host", "127.0.0.1", "--nthreads", "1",
                          "--no-nanny", "--no-dashboard", "--name", f"w{i}",
                          "--memory-limit", "0", "--death-timeout", "120",
                          "--local-directory", str(logs / f"w{i}")], f"worker{i}.log")
                   for i in range(n_workers)]
        with Client(address, timeout=f"{STARTUP_TIMEOUT_S:.0f}s") as client:
            client.wait_for_workers(n_workers, timeout=STARTUP_TIMEOUT_S)
        yield LoopbackCluster(address, sched, workers)
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(p.pid, signal.SIGTERM)
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(p.pid, signal.SIGKILL)
                p.wait(timeout=20)
