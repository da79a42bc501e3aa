"""Compiled kernels of the cascade (numba, no fastmath): pure functions on float64 arrays.

The plain-Python stages (``flightcore.stages``, ``flightcore.mixer``) are the reference; the
kernels here follow them operation for operation, so both give the same numbers (to the last
bits where both call the same libm functions). Import of numba is lazy and optional:
``available()`` says whether the compiled path can be used.
"""

from __future__ import annotations

import sys
import warnings
from collections.abc import Callable
from typing import Any

_NUMBA: Any = None
_TRIED = False


def available() -> bool:
    """True when numba imports; otherwise warn once (one line) and return False."""
    global _NUMBA, _TRIED
    if not _TRIED:
        _TRIED = True
        try:
            import numba
        except Exception as exc:                    # ImportError, or a broken llvmlite
            warnings.warn(f"numba unavailable ({exc.__class__.__name__}: {exc}); "
                          f"using the reference engine", RuntimeWarning, stacklevel=2)
        else:
            _NUMBA = numba
    return _NUMBA is not None


def njit(fn: Callable[..., Any]) -> Callable[..., Any]:
    """``numba.njit(cache=True)`` (no fastmath: results must match the reference).

    The compiled call keeps the GIL (no ``nogil``): in a real-time vehicle the control tick
    is the GIL's owner, and a kernel that let it go gave the I/O or MQTT thread a chance to
    take it in the middle of the tick, which then waited for it to come back (a wake-up of a
    sleeping thread, on a VM a vCPU the host has to run again). Nothing here calls kernels
    from several threads at once (sweeps run one thread per process).
    Without numba the plain function is returned, so the modules still import.
    """
    try:
        import numba
    except Exception:
        return fn
    return numba.njit(cache=True)(fn)


def pnjit(fn: Callable[..., Any]) -> Callable[..., Any]:
    """``njit`` with ``parallel=True`` (loops over ``prange`` run on all cores)."""
    try:
        import numba
    except Exception:
        return fn
    return numba.njit(cache=True, parallel=True)(fn)


try:
    from numba import prange
except Exception:                                   # plain range without numba
    prange = range


def drop_stale_cache(stamp: str, sources: list[str], cached: list[str]) -> None:
    """Delete numba's on-disk cache of the ``cached`` module files when any of ``sources``
    changed.

    numba checks only the source file of the function it caches, so a compiled loop in one
    module would keep inlined stale copies of kernels edited in another. A digest of all the
    sources, kept beside the cache as ``<stamp>.digest``, catches that. Best effort: I/O errors
    are ignored (a read-only install keeps its cache).
    """
    import hashlib
    from pathlib import Path

    try:
        digest = hashlib.sha256(b"".join(Path(f).read_bytes() for f in sources)).hexdigest()
        first = Path(cached[0])
        mark = first.parent / "__pycache__" / f"flightcore-fast-{stamp}.digest"
        if mark.is_file() and mark.read_text() == digest:
            return
        for f in map(Path, cached):
            for pattern in (f"{f.stem}.*.nbi", f"{f.stem}.*.nbc"):
                for old in (f.parent / "__pycache__").glob(pattern):
                    old.unlink()
        mark.parent.mkdir(exist_ok=True)
        mark.write_text(digest)
    except OSError:
        pass


def here(*names: str) -> list[str]:
    """Paths of the named modules of this package (for ``drop_stale_cache``)."""
    from pathlib import Path

    return [str(Path(__file__).parent / f"{n}.py") for n in names]


def announce_compile(what: str, dispatcher: Any) -> None:
    """Say on stderr (one line) when ``dispatcher`` has no on-disk cache yet: the first-ever
    compile takes tens of seconds, later starts load the cache."""
    try:
        index = dispatcher._cache._cache_file._index_path   # numba's on-disk index
    except AttributeError:
        return
    import os

    if not os.path.exists(index) and not dispatcher.signatures:
        print(f"flightcore: compiling the {what} (first run only, cached in "
              f"{os.path.dirname(index)})", file=sys.stderr, flush=True)
