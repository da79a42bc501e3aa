"""A pymavlink script flies the paper helix through ``flightcore sitl`` (shortened; the full
helix and the RMSE ratio against the offline run are in bench/bench_interop.py).

SET_POSITION_TARGET_LOCAL_NED at 50 Hz with position, velocity and acceleration feed-forward,
the helix shifted to start at the takeoff point, with malformed setpoints mixed in at 10 Hz.
"""

from __future__ import annotations

import pytest

from tests.integration.pymavlink_client import HelixResult, PymavlinkClient, fly_helix, takeoff
from tests.integration.sitl_harness import SitlVehicle, in_realtime_thread

pytestmark = [pytest.mark.interop, pytest.mark.slow]

HELIX_S = 8.0


def _fly(client: PymavlinkClient) -> HelixResult:
    client.wait_heartbeat(10.0)
    takeoff(client, 2.0)
    return fly_helix(client, HELIX_S, rate_hz=50.0, bad_every=5)


def test_pymavlink_flies_paper_helix_with_feed_forward() -> None:
    # vehicle and script real time (SCHED_FIFO where permitted): the bounds below are in wall
    # time, which a CPU hog beside normal-priority processes breaks (on a loaded 2-core
    # machine the vehicle's 100 Hz LOCAL_POSITION_NED fell to 70 % without it)
    vehicle = SitlVehicle(realtime=True)
    vehicle.start()
    client = PymavlinkClient(vehicle.ports.api_remote, vehicle.ports.sysid)
    try:
        result = in_realtime_thread(_fly, client)
    except AssertionError as exc:
        raise AssertionError(f"{exc}\n{vehicle.output()}") from exc
    finally:
        client.close()
        vehicle.stop()
    # SIGINT is a clean shutdown that writes --stats-json, which counted our setpoints
    assert vehicle.returncode == 0, vehicle.output()
    assert vehicle.stats is not None, vehicle.output()
    counters = vehicle.stats["vehicle"]
    assert counters.get("rx_position_target", 0) >= result.setpoints, counters
    # every malformed setpoint (NaN, inf, out of range, unknown frame, empty mask, FORCE bit;
    # 10 Hz, each right after a good one) was dropped and counted, and the flight below is
    # tracked as without them
    assert result.bad_sent == result.setpoints // 5 > 0
    assert counters.get("bad_input", 0) >= result.bad_sent, counters
    # the vehicle reported its position throughout (LOCAL_POSITION_NED at the requested 100 Hz)
    assert result.t_s.size + result.left_out > 0.8 * 100 * HELIX_S, result.t_s.size
    assert result.setpoints >= 0.95 * 50 * (HELIX_S - result.frozen_s)   # slots lost to a freeze
                                                                          # of this process
    # it followed the helix: 8 s at 5-7 m/s is ~45 m of path; ignored feed-forward leaves it
    # metres behind. Offline the same flight has RMSE ~3 cm after 2 s and ~0.1 m max (the bench
    # compares precisely); the bounds are loose because a stalled client or vehicle process on a
    # busy 2-core machine shows up as tracking error.
    why = (f"send lateness max {1000 * result.send_late_max_s:.0f} ms, "
           f"vehicle stats {vehicle.stats}")
    assert result.rmse_m(from_s=2.0) < 0.3, (result.rmse_m(from_s=2.0), why)
    assert result.max_error_m(from_s=2.0) < 2.0, (result.max_error_m(from_s=2.0), why)
    climb = result.start_ned_m[2] - result.pos_ned_m[-1, 2]
    assert climb == pytest.approx(HELIX_S, abs=0.5)
