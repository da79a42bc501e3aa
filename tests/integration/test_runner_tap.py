"""The runner's outgoing-message tap: every sent message reaches each ``on_send`` callback."""

from __future__ import annotations

import argparse
import threading
import time
from typing import Any


def test_every_outgoing_message_reaches_the_taps() -> None:
    from bridge.runner import Runner
    from tests.ports import free_port
    from tools.sitl_cli import register
    from tools.sitl_setup import build_options

    p = argparse.ArgumentParser()
    register(p.add_subparsers())
    args = p.parse_args(["sitl", "--api-port", str(free_port()), "--api-remote",
                         f"127.0.0.1:{free_port()}", "--gcs-port", str(free_port()),
                         "--gcs-remote", f"127.0.0.1:{free_port()}"])
    r = Runner(build_options(args))
    seen: list[tuple[str, str]] = []
    lock = threading.Lock()

    def tap(msg: Any, link: Any) -> None:
        with lock:
            seen.append((msg.get_type(), link.name))

    def broken(msg: Any, link: Any) -> None:
        raise RuntimeError("tap bug")

    r.on_send += [broken, tap]
    r.start()
    try:
        end = time.monotonic() + 20.0
        while time.monotonic() < end:
            with lock:
                names = set(seen)
            if {("HEARTBEAT", "gcs"), ("HEARTBEAT", "api"), ("STATUSTEXT", "gcs")} <= names:
                break
            time.sleep(0.1)
        assert {("HEARTBEAT", "gcs"), ("HEARTBEAT", "api"), ("STATUSTEXT", "gcs")} <= names
        assert r.errors >= 1                      # the broken tap was counted, not fatal
    finally:
        r.shutdown()
