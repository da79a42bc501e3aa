"""Other threads work between control ticks: ``TickSchedule.between_ticks`` and the MQTT
thread's event loop built on it (``bridge.mqtt_vehicle.run_between_ticks``). Threads and the
clock, so integration; every wait is bounded."""

from __future__ import annotations

import asyncio
import threading
import time

from bridge.design_pool import IO_GUARD_S, TickSchedule
from bridge.mqtt_vehicle import run_between_ticks

PATIENT_S = 30.0          # a wait that must end by a tick, not by its own timeout


def test_no_wait_while_the_next_tick_is_far() -> None:
    sched = TickSchedule(wait_max_s=PATIENT_S)
    sched.period_s = 1.0
    sched.next_deadline = time.perf_counter() + 10.0
    t0 = time.perf_counter()
    sched.between_ticks()
    assert sched.io_waits == 0
    assert time.perf_counter() - t0 < 5.0


def test_no_wait_for_a_loop_more_than_a_period_behind() -> None:
    """Starved and catching up: telemetry is not throttled to one unit per tick."""
    sched = TickSchedule(wait_max_s=PATIENT_S)
    sched.period_s = 0.002
    sched.next_deadline = time.perf_counter() - 1.0
    sched.between_ticks()
    assert sched.io_waits == 0


def test_a_due_tick_is_waited_for_until_it_is_done() -> None:
    sched = TickSchedule(wait_max_s=PATIENT_S)
    sched.period_s = 60.0                    # "due", however late this thread runs
    sched.next_deadline = time.perf_counter() + IO_GUARD_S / 2
    seen: list[int] = []
    waiter = threading.Thread(target=lambda: (sched.between_ticks(), seen.append(sched.tick_seq)))
    waiter.start()
    deadline = time.monotonic() + PATIENT_S
    while sched.io_waits == 0 and time.monotonic() < deadline:
        time.sleep(0.001)
    assert sched.io_waits == 1
    assert not seen                          # still waiting: the tick has not run
    sched.ticked(time.perf_counter() + 10.0)
    waiter.join(PATIENT_S)
    assert seen == [1]                       # it returned because the tick was done


def test_stop_ends_the_wait() -> None:
    sched = TickSchedule(wait_max_s=PATIENT_S)
    sched.period_s = 60.0
    sched.next_deadline = time.perf_counter() + IO_GUARD_S / 2
    stop = threading.Event()
    stop.set()
    t0 = time.perf_counter()
    sched.between_ticks(stop)
    assert time.perf_counter() - t0 < PATIENT_S / 2


def test_the_mqtt_event_loop_asks_before_every_round_of_callbacks() -> None:
    rounds: list[float] = []
    steps = 20

    async def main() -> None:
        for _ in range(steps):
            await asyncio.sleep(0)           # one round of the loop each

    run_between_ticks(main(), lambda: rounds.append(time.perf_counter()))
    assert len(rounds) >= steps


def test_without_a_schedule_it_is_plain_asyncio_run() -> None:
    done: list[bool] = []

    async def main() -> None:
        await asyncio.sleep(0)
        done.append(True)

    run_between_ticks(main(), None)
    assert done == [True]


def test_link_asks_before_every_datagram() -> None:
    """The I/O thread's unit of receive work is one datagram (read and parsed), not a poll's
    batch of up to MAX_DATAGRAMS_PER_POLL: ``before_each`` (the vehicle's ``between_ticks``)
    runs before each one, so a burst cannot run past a deadline by more than one parse."""
    import socket

    from pymavlink.dialects.v20 import common as mav

    from bridge.link import Link
    from bridge.streams import LinkKind

    link = Link("api", LinkKind.API, ("127.0.0.1", 0), ("127.0.0.1", 9), 1, 1)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        m = mav.MAVLink(None, srcSystem=255, srcComponent=190)
        for _ in range(5):
            tx.sendto(bytes(mav.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(m)),
                      link.bind_addr)
        calls: list[int] = []
        got: list = []
        deadline = time.monotonic() + 10.0
        while len(got) < 5 and time.monotonic() < deadline:
            time.sleep(0.01)
            got += link.recv(before_each=lambda: calls.append(1))
        assert len(got) == 5
        assert len(calls) >= 5 + 1        # one per datagram, one for the read that found none
    finally:
        tx.close()
        link.close()


def test_a_design_in_flight_does_not_hold_the_vehicle_s_exit() -> None:
    """concurrent.futures joins its worker processes at interpreter exit, however long the
    running item takes: a vehicle stopped while a design ran in its design process waited
    for it (a loaded suite saw a vehicle take more than 20 s to exit on SIGINT).
    ``DesignPool.shutdown`` kills the worker; the design waiting on it raises."""
    import subprocess
    import sys
    import textwrap

    script = textwrap.dedent("""
        import threading, time
        import flightcore.design as fd
        def endless(config, model):              # a design that does not end
            time.sleep(120)
        fd.design = endless
        from bridge.design_pool import DesignPool
        pool = DesignPool()
        err = []
        def ask():
            try:
                pool.design(None, None)
            except RuntimeError as exc:
                err.append(exc)
        th = threading.Thread(target=ask, daemon=True)
        th.start()
        time.sleep(1.0)                      # the worker is forked and running the design
        pool.shutdown()
        th.join(30)
        print("raised" if err else "no error")
    """)
    t0 = time.monotonic()
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         timeout=100)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "raised"
    assert time.monotonic() - t0 < 60.0            # not the design's 120 s
