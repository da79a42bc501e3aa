"""Unit tests are pure: no sockets, processes, sleeps or threads (tests/integration has those).

Enforced, so a test that starts to need one fails here with a clear message instead of
becoming timing-dependent on a loaded machine.
"""

from __future__ import annotations

import socket
import subprocess
import threading
import time
from typing import Any

import pytest


def _forbidden(what: str) -> Any:
    def refuse(*_a: Any, **_k: Any) -> Any:
        raise AssertionError(f"unit tests must not use {what}: move the test to "
                             "tests/integration")
    return refuse


@pytest.fixture(autouse=True)
def _pure(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(socket, "socket", _forbidden("sockets"))
    monkeypatch.setattr(socket, "socketpair", _forbidden("sockets"))
    monkeypatch.setattr(subprocess, "Popen", _forbidden("subprocesses"))
    monkeypatch.setattr(time, "sleep", _forbidden("time.sleep"))
    monkeypatch.setattr(threading.Thread, "start", _forbidden("threads"))
