"""Shared fixtures: paths, the real-client policy, free loopback ports."""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import pytest

from bridge.realtime import single_threaded_blas

single_threaded_blas()      # as the flightcore command: the tests' clients run real time too

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"
IN_CI = bool(os.environ.get("FLIGHTCORE_REQUIRE_REAL_CLIENTS"))
# Longest wait for a spawned process to start up (interpreter, numpy/scipy/control imports,
# controller design). Measured: over 20 s with both cores under stress-ng and other load; a
# wait that only bounds a failure costs nothing when things work.
STARTUP_S = 90.0
# The suite's own LQR memo (flightcore.lqr_cache), inherited by every vehicle it spawns: the
# first design of each problem imports python-control, later vehicles start without it. Never
# the user's cache, so a run depends on nothing left by an earlier one.
_OWN_CACHE = "FLIGHTCORE_CACHE_DIR" not in os.environ
if _OWN_CACHE:
    os.environ["FLIGHTCORE_CACHE_DIR"] = tempfile.mkdtemp(prefix="fc-test-cache-")


def require_tool(available: bool, what: str) -> None:
    """Skip when a real tool is missing locally; fail instead in CI (a skipped interop test is a
    failure there, see .ci/run)."""
    if available:
        return
    if IN_CI:
        pytest.fail(f"{what} is required in CI but not available")
    pytest.skip(f"{what} not available")


@pytest.fixture
def shared_dir() -> Path:
    """../shared (the paper, real tlogs); tests that need it skip when it is absent."""
    if not SHARED.is_dir():
        pytest.skip("../shared is absent")
    return SHARED


@pytest.fixture
def realdata_dir(shared_dir: Path) -> Path:
    d = shared_dir / "realdata"
    if not d.is_dir():
        pytest.skip("../shared/realdata is absent")
    return d


def pytest_sessionfinish(session: pytest.Session) -> None:
    if _OWN_CACHE:
        shutil.rmtree(os.environ["FLIGHTCORE_CACHE_DIR"], ignore_errors=True)


def pytest_sessionstart(session: pytest.Session) -> None:
    """Compile the numba kernels once (or load them from the disk cache) before any test runs:
    a `flightcore sitl` subprocess started by a test would otherwise compile them inside its
    ready-line timeout on a fresh checkout."""
    try:
        import numba  # noqa: F401
    except ImportError:
        return
    from flightcore.fast.cascade import warm as warm_cascade
    from sitl.fast import engine
    from sitl.fast.realtime import warm as warm_plant

    engine.warm()
    engine.warm(parallel=True)
    warm_plant()
    warm_cascade()
