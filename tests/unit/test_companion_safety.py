"""The companion's safety monitor and takeover detection, driven with typed inputs."""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as mav

from bridge.companion.safety import SafetyInputs, SafetyLimits, StopReason, check, takeover

LIMITS = SafetyLimits(estimate_timeout_s=0.3, link_loss_s=1.0, max_error_m=2.0)


def _inputs(**kw: object) -> SafetyInputs:
    base = dict(now_s=100.0, estimate_rx_s=99.99, link_rx_s=99.99, pos_error_m=0.01,
                in_control=True, mode_offboard=True, takeover="")
    base.update(kw)
    return SafetyInputs(**base)  # type: ignore[arg-type]


def test_all_well_keeps_streaming() -> None:
    assert check(_inputs(), LIMITS) is None
    assert check(_inputs(pos_error_m=math.nan), LIMITS) is None


def test_stale_estimate_stops() -> None:
    stop = check(_inputs(estimate_rx_s=99.6), LIMITS)
    assert stop is not None and stop.reason is StopReason.STALE_ESTIMATE
    assert "400 ms" in stop.text()


def test_link_loss_stops_and_is_reported_before_the_stale_estimate() -> None:
    stop = check(_inputs(estimate_rx_s=98.0, link_rx_s=98.5), LIMITS)
    assert stop is not None and stop.reason is StopReason.LINK_LOST
    # nothing at all for longer than the estimate bound: the link, not the estimate
    stop = check(_inputs(estimate_rx_s=99.5, link_rx_s=99.5), LIMITS)
    assert stop is not None and stop.reason is StopReason.LINK_LOST
    # a heartbeat that came just after the last estimate does not make it a stale estimate
    stop = check(_inputs(estimate_rx_s=99.6, link_rx_s=99.61), LIMITS)
    assert stop is not None and stop.reason is StopReason.LINK_LOST


def test_position_error_beyond_bound_stops() -> None:
    stop = check(_inputs(pos_error_m=2.5), LIMITS)
    assert stop is not None and stop.reason is StopReason.POSITION_ERROR
    assert len(stop.text()) <= 50
    # not flying our commands yet (before OFFBOARD, or after a takeover): not our error
    assert check(_inputs(pos_error_m=2.5, in_control=False), LIMITS) is None


def test_leaving_offboard_stops_only_once_we_had_control() -> None:
    assert check(_inputs(in_control=False, mode_offboard=False), LIMITS) is None
    stop = check(_inputs(in_control=True, mode_offboard=False), LIMITS)
    assert stop is not None and stop.reason is StopReason.MODE_CHANGED


def test_a_takeover_seen_in_the_router_stops_before_the_next_heartbeat() -> None:
    stop = check(_inputs(takeover="LAND commanded by a GCS"), LIMITS)
    assert stop is not None and stop.reason is StopReason.MODE_CHANGED


def test_takeover_commands() -> None:
    # commander handle_command: DO_SET_MODE selects the custom (main, sub) mode
    assert "HOLD" in takeover(mav.MAV_CMD_DO_SET_MODE, 4, 3)
    assert takeover(mav.MAV_CMD_DO_SET_MODE, 6, 0) == ""          # OFFBOARD: still ours
    assert takeover(mav.MAV_CMD_DO_SET_MODE, math.nan, 0) == ""
    assert "LAND" in takeover(mav.MAV_CMD_NAV_LAND, math.nan, math.nan)
    assert "RTL" in takeover(mav.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0, 0)
    assert takeover(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 32, 1e4) == ""
