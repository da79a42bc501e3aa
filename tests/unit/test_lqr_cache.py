"""The on-disk LQR memo: a hit equals python-control's gain bit for bit and needs no
python-control; a damaged, unwritable or disabled cache only means designing again."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from flightcore import lqr_cache
from flightcore.design import _lqr_control, lqr
from flightcore.linearize import integral_axis_model

A, B = integral_axis_model()
Q, R = np.diag([1.0, 20.0, 5.0]), np.array([[0.5]])


@pytest.fixture
def cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.setenv("FLIGHTCORE_CACHE_DIR", str(tmp_path))
    return tmp_path / "lqr"


def test_a_hit_is_bit_identical_and_needs_no_python_control(
        cache: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    fresh = lqr(A, B, Q, R)
    assert len(list(cache.glob("*.json"))) == 1
    monkeypatch.setitem(sys.modules, "control", None)      # `import control` now fails
    hit = lqr(A, B, Q, R)
    assert hit.tobytes() == fresh.tobytes() and hit.shape == fresh.shape
    with pytest.raises(ImportError):
        lqr(A, B, np.diag([2.0, 20.0, 5.0]), R)            # a new problem needs the library


def test_a_damaged_entry_is_designed_again_and_rewritten(cache: Path) -> None:
    fresh = lqr(A, B, Q, R)
    (entry,) = cache.glob("*.json")
    own = f'{{"key": "{entry.stem}", '
    for damage in ("", "{", '{"key": "x", "k": [[1.0]]}', own + '"k": [[NaN]]}', own + '"k": 3}'):
        entry.write_text(damage)
        assert lqr(A, B, Q, R).tobytes() == fresh.tobytes()
    assert lqr_cache.load(entry.stem) is not None


def test_an_unusable_directory_only_means_designing(tmp_path: Path,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    monkeypatch.setenv("FLIGHTCORE_CACHE_DIR", str(blocker))
    np.testing.assert_array_equal(lqr(A, B, Q, R), _lqr_control(A, B, Q, R))
    monkeypatch.setenv("FLIGHTCORE_CACHE_DIR", lqr_cache.OFF)
    assert lqr_cache.cache_dir() is None
    np.testing.assert_array_equal(lqr(A, B, Q, R), _lqr_control(A, B, Q, R))


def test_the_key_covers_every_matrix_and_the_solver_versions(
        monkeypatch: pytest.MonkeyPatch) -> None:
    base = lqr_cache.key(A, B, Q, R)
    for args in ((A + 1e-15, B, Q, R), (A, 2 * B, Q, R), (A, B, 2 * Q, R), (A, B, Q, 2 * R),
                 (A, B.T, Q, R)):
        assert lqr_cache.key(*args) != base
    monkeypatch.setattr(lqr_cache, "_solver_versions", lambda: ("control=0.0",))
    assert lqr_cache.key(A, B, Q, R) != base


def test_cache_dir_follows_the_environment(tmp_path: Path,
                                           monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("FLIGHTCORE_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert lqr_cache.cache_dir() == tmp_path / "flightcore" / "lqr"
    monkeypatch.setenv("FLIGHTCORE_CACHE_DIR", str(tmp_path / "c"))
    assert lqr_cache.cache_dir() == tmp_path / "c" / "lqr"
