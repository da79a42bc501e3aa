"""Hostile load while flying a circle in OFFBOARD: the short version of ``bench fuzz``.

Random and mutated datagrams at both links, a 10 kHz setpoint flood on the GCS link and 10
extra clients on the API link: the vehicle must not crash (no handler error, clean exit, still
sending heartbeats), keep its loop rate, keep tracking, and count what it drops. Timing figures
against the floor are the benchmark's job (``python -m bench fuzz``), not asserted here.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from bench.bench_fuzz import Hostile, fly


def _check(run: dict, tolerance_m: float = 0.3) -> None:
    assert run["alive_at_end"] and run["exit_code"] == 0, run.get("stderr_tail")
    assert run["handler_errors"] == 0, run
    assert run["heartbeats_last_1_5_s"] > 0, run
    assert run["rate_hz"] > 0.9 * run["target_hz"], run
    assert run["samples"] > 50 and run["target_rmse_m"] < tolerance_m, run


def test_generator_covers_every_kind() -> None:
    gen = Hostile(7)
    for _ in range(2000):
        assert 0 < len(gen.next()) <= 2048 + 300
    assert all(n > 100 for n in gen.counts.values()), gen.counts


def test_fuzzed_links_keep_flying(tmp_path: Path) -> None:
    run = fly("fuzz", 15.0, 6000, tmp_path, seed=3, floor=False)
    assert run["hostile_sent"] >= 6000
    _check(run)
    counters = run["vehicle_counters"]
    links = run["links"]
    assert sum(ln.get("rx_partial_frame", 0) for ln in links.values()) > 0, links
    assert counters.get("bad_input", 0) + counters.get("not_for_us", 0) > 0, counters


@pytest.mark.parametrize("kind", ["flood", "clients"])
def test_flood_and_many_clients_keep_flying(kind: str, tmp_path: Path) -> None:
    run = fly(kind, 12.0, 0, tmp_path, floor=False)
    _check(run)
    if kind == "flood":
        gcs = run["links"]["gcs"]
        assert gcs.get("rx_rate_limited", 0) > 0, gcs      # dropped, and counted


def test_a_truncated_frame_does_not_swallow_the_next_datagram() -> None:
    import socket
    import time

    from pymavlink.dialects.v20 import common as mav

    from bridge.link import Link
    from bridge.streams import LinkKind

    link = Link("api", LinkKind.API, ("127.0.0.1", 0), ("127.0.0.1", 9), 1, 1)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        m = mav.MAVLink(None, srcSystem=255, srcComponent=190)
        hb = bytes(mav.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(m))
        tx.sendto(hb[:9], link.bind_addr)          # a header promising a payload
        tx.sendto(hb, link.bind_addr)
        msgs: list = []
        deadline = time.monotonic() + 10.0
        while not msgs and time.monotonic() < deadline:
            time.sleep(0.01)
            msgs = [x for x in link.recv() if x.get_type() == "HEARTBEAT"]
        assert len(msgs) == 1 and link.stats["rx_partial_frame"] == 1
    finally:
        tx.close()
        link.close()
