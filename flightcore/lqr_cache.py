"""On-disk memo of python-control's LQR gains, so a vehicle that starts with a design it has
seen before does not import python-control at all.

Importing python-control costs ~4.5 s of CPU on a 2-core test machine (scipy.signal and
matplotlib come with it), far more than the design itself (~0.1 s), and every ``flightcore
sitl`` start paid it. The memo maps the exact problem (A, B, Q, R as float64 bytes) and the
versions of python-control, SciPy and NumPy that solve it to the gain python-control returned,
so a hit is bit-identical to a fresh design by the same libraries. Any problem with the cache
directory (missing, unwritable, a damaged entry) only means the gain is designed again.

The directory is ``$FLIGHTCORE_CACHE_DIR/lqr``, else ``$XDG_CACHE_HOME/flightcore/lqr``, else
``~/.cache/flightcore/lqr``; ``FLIGHTCORE_CACHE_DIR=off`` disables the memo.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import json
import os
import tempfile
from pathlib import Path

import numpy as np

FORMAT = 1          # bump when the entry layout or the meaning of a key changes
OFF = "off"


def cache_dir() -> Path | None:
    """The memo's directory (not created here), or None when disabled."""
    root = os.environ.get("FLIGHTCORE_CACHE_DIR")
    if root == OFF:
        return None
    if root:
        return Path(root) / "lqr"
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg) if xdg else Path.home() / ".cache"
    return base / "flightcore" / "lqr"


@functools.cache
def _solver_versions() -> tuple[str, ...]:
    from importlib.metadata import PackageNotFoundError, version

    out = []
    for dist in ("control", "scipy", "numpy"):
        try:
            out.append(f"{dist}={version(dist)}")
        except PackageNotFoundError:
            out.append(f"{dist}=?")
    return tuple(out)


def key(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> str:
    """sha256 of the problem and of the solver versions (hex)."""
    h = hashlib.sha256(f"lqr-memo {FORMAT} {' '.join(_solver_versions())}".encode())
    for m in (A, B, Q, R):
        a = np.ascontiguousarray(m, dtype=np.float64)
        h.update(repr(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def load(k: str) -> np.ndarray | None:
    """The gain stored under ``k``, or None (absent, disabled or unreadable)."""
    d = cache_dir()
    if d is None:
        return None
    try:
        doc = json.loads((d / f"{k}.json").read_text())
        gain = np.array(doc["k"], dtype=np.float64)
        if doc["key"] != k or gain.ndim != 2 or not np.all(np.isfinite(gain)):
            return None
        return gain
    except (OSError, ValueError, KeyError, TypeError):
        return None


def store(k: str, gain: np.ndarray) -> None:
    """Keep ``gain`` under ``k`` (atomically: a reader sees the whole entry or none)."""
    d = cache_dir()
    if d is None:
        return
    # repr of a Python float round-trips exactly, so a hit is bit-identical
    text = json.dumps({"key": k, "k": np.asarray(gain, dtype=np.float64).tolist()})
    with contextlib.suppress(OSError):
        d.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=d, prefix=".lqr-", suffix=".tmp")
        try:
            with os.fdopen(fd, "w") as f:
                f.write(text)
            os.replace(tmp, d / f"{k}.json")
        except OSError:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
