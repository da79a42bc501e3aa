"""Routing decisions of the companion router (mavlink-router rules), driven with typed inputs."""

from __future__ import annotations

from bridge.companion.router import LinkId, Route, Router, Target, target_of

AP, GCS = LinkId.AUTOPILOT, LinkId.GCS
OWN = (1, 191)
HEARTBEAT, COMMAND_LONG, COMMAND_ACK, SET_POS = 0, 76, 77, 84


def _router(**kw: object) -> Router:
    r = Router(OWN, **kw)  # type: ignore[arg-type]
    r.route(AP, 1, 1, HEARTBEAT)              # the autopilot is seen on its link
    r.route(GCS, 255, 230, HEARTBEAT)         # MAVProxy on the GCS link
    return r


def test_broadcast_goes_to_every_other_link_and_to_us() -> None:
    r = Router(OWN)
    assert r.route(AP, 1, 1, HEARTBEAT) == Route((GCS,), True)
    assert r.route(GCS, 255, 230, HEARTBEAT) == Route((AP,), True)


def test_never_back_out_on_the_link_it_came_in_on() -> None:
    r = _router()
    for link, src in ((AP, (1, 1)), (GCS, (255, 230))):
        for target in (Target(), Target(0, 0), Target(1, 1), Target(255, 230), Target(7, 0)):
            assert link not in r.route(link, *src, COMMAND_LONG, target).links


def test_targeted_to_the_autopilot_goes_only_to_its_link() -> None:
    r = _router()
    assert r.route(GCS, 255, 230, COMMAND_LONG, Target(1, 1)) == Route((AP,), False)


def test_ack_for_the_gcs_goes_to_the_gcs_and_ids_are_not_rewritten() -> None:
    r = _router()
    assert r.route(AP, 1, 1, COMMAND_ACK, Target(255, 230)) == Route((GCS,), False)


def test_messages_for_our_component_stay_here() -> None:
    r = _router()
    assert r.route(AP, 1, 1, COMMAND_ACK, Target(1, 191)) == Route((), True)
    assert r.route(GCS, 255, 230, COMMAND_LONG, Target(1, 191)) == Route((), True)


def test_component_broadcast_to_our_system_reaches_us_and_the_autopilot() -> None:
    r = _router()
    assert r.route(GCS, 255, 230, COMMAND_LONG, Target(1, 0)) == Route((AP,), True)


def test_own_ids_from_outside_and_a_system_on_the_wrong_link_are_loops() -> None:
    r = _router()
    assert r.route(GCS, *OWN, HEARTBEAT).dropped
    looped = r.route(GCS, 1, 1, HEARTBEAT)       # the autopilot's own message came back round
    assert looped.links == () and "loop" in looped.dropped
    assert r.counts["dropped"] == 2


def test_unknown_target_falls_back_to_the_other_links() -> None:
    r = _router()
    assert r.route(AP, 1, 1, COMMAND_ACK, Target(42, 0)) == Route((GCS,), False)


def test_listen_mode_intercepts_gcs_setpoints() -> None:
    r = _router(intercept=frozenset({SET_POS}))
    assert r.route(GCS, 255, 230, SET_POS, Target(1, 1)) == Route((), True)
    assert r.route(GCS, 255, 230, COMMAND_LONG, Target(1, 1)) == Route((AP,), False)


def test_target_of_reads_pymavlink_messages() -> None:
    from pymavlink.dialects.v20 import common as mav
    cmd = mav.MAVLink_command_long_message(1, 1, 176, 0, 1, 4, 3, 0, 0, 0, 0)
    assert target_of(cmd) == Target(1, 1)
    hb = mav.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)
    assert target_of(hb) == Target()
