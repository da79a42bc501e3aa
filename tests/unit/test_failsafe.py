"""bridge.failsafe against PX4's failsafe framework (commander/failsafe/framework.cpp,
failsafe.cpp): each test names the PX4 function whose rule it checks."""

from __future__ import annotations

from dataclasses import replace

import pytest
from pymavlink.dialects.v20 import common as mav

from bridge.battery_checks import BatteryThresholds, battery_warning, latch_battery_warning
from bridge.failsafe import (
    Action,
    BatteryWarning,
    Cause,
    Decision,
    FailsafeFlags,
    FailsafeMemory,
    FailsafeParams,
    NavState,
    VehicleState,
    update,
)

OK = FailsafeFlags()
P = FailsafeParams()


class Run:
    """Drive ``update`` at 10 Hz like the commander does."""

    def __init__(self, params: FailsafeParams = P, mode: NavState = NavState.OFFBOARD,
                 armed: bool = True) -> None:
        self.params, self.mode, self.armed = params, mode, armed
        self.mem = FailsafeMemory()
        self.t = 0.0
        self.texts: list[str] = []
        self.last: Decision | None = None
        self.step(OK)                  # disarmed boot tick, then arm
        self.t = 10.0                  # well past the early-takeoff window after arming
        self.step(OK)

    def step(self, flags: FailsafeFlags, *, mode: NavState | None = None,
             dt: float = 0.1) -> Decision:
        updated = mode is not None
        if mode is not None:
            self.mode = mode
        self.t += dt
        self.mem, d = update(self.mem, self.t, VehicleState(self.armed, self.mode), flags,
                             self.params, updated)
        self.texts += [n.text for n in d.notices]
        self.last = d
        return d

    def hold(self, flags: FailsafeFlags, seconds: float) -> Decision:
        d = self.last
        for _ in range(round(seconds / 0.1)):
            d = self.step(flags)
        assert d is not None
        return d


def test_nothing_fires_while_disarmed():
    """FailsafeBase::getSelectedAction: not armed -> Action::None (today's vehicle fired)."""
    r = Run(armed=False)
    d = r.step(replace(OK, offboard_lost=True, gcs_lost=True, geofence_breached=True,
                       battery_warning=BatteryWarning.EMERGENCY))
    assert d.action is Action.NONE and not d.in_failsafe
    assert d.nav_state is NavState.OFFBOARD


@pytest.mark.parametrize(("obl", "action", "nav"), [
    (0, Action.RTL, NavState.AUTO_RTL),            # Position mode -> no RC -> NAV_RCL_ACT (RTL)
    (1, Action.RTL, NavState.AUTO_RTL),            # Altitude mode -> same
    (2, Action.RTL, NavState.AUTO_RTL),            # Stabilized -> same
    (3, Action.RTL, NavState.AUTO_RTL),
    (4, Action.LAND, NavState.AUTO_LAND),
    (5, Action.HOLD, NavState.AUTO_LOITER),
    (6, Action.TERMINATE, NavState.TERMINATION),
    (7, Action.DISARM, NavState.OFFBOARD),
])
def test_offboard_loss_each_com_obl_rc_act(obl, action, nav):
    """Failsafe::checkModeFallback + fromOffboardLossActParam; without manual control the
    Position/Altitude/Stabilized fallbacks become NAV_RCL_ACT's action
    (manualControlLossFallbackAction)."""
    r = Run(replace(P, com_obl_rc_act=obl))
    d = r.step(replace(OK, offboard_lost=True))
    assert (d.action, d.nav_state) == (action, nav)
    assert d.in_failsafe
    assert d.user_mode is NavState.OFFBOARD          # the user's intention is kept


def test_offboard_loss_with_manual_control_falls_back_to_position_mode():
    """Failsafe::fromOffboardLossActParam: 0 = FallbackPosCtrl when sticks are there."""
    r = Run()
    d = r.step(replace(OK, offboard_lost=True, manual_control_lost=False))
    assert (d.action, d.nav_state) == (Action.FALLBACK_POSCTRL, NavState.POSCTL)


def test_offboard_loss_nav_rcl_act_land():
    """Failsafe::manualControlLossFallbackAction reads NAV_RCL_ACT (3 = Land)."""
    r = Run(replace(P, nav_rcl_act=3))
    assert r.step(replace(OK, offboard_lost=True)).action is Action.LAND


def test_offboard_loss_clears_when_setpoints_return():
    """The mode fallback clears WhenConditionClears: setpoints back -> OFFBOARD again."""
    r = Run(replace(P, com_obl_rc_act=5))
    assert r.step(replace(OK, offboard_lost=True)).action is Action.HOLD
    d = r.step(OK)
    assert (d.action, d.nav_state) == (Action.NONE, NavState.OFFBOARD)


def test_offboard_loss_rtl_without_home_lands():
    """FailsafeBase::getSelectedAction fallthrough: RTL cannot run without home -> Land."""
    r = Run(replace(P, com_obl_rc_act=3))
    d = r.step(replace(OK, offboard_lost=True, home_invalid=True))
    assert (d.action, d.nav_state) == (Action.LAND, NavState.AUTO_LAND)


def test_offboard_loss_then_user_switches_mode():
    """A mode change takes over (user_intended_mode_updated): the new mode flies."""
    r = Run(replace(P, com_obl_rc_act=5))
    r.step(replace(OK, offboard_lost=True))
    d = r.step(replace(OK, offboard_lost=True), mode=NavState.AUTO_LAND)
    assert (d.action, d.nav_state) == (Action.NONE, NavState.AUTO_LAND)


def test_gcs_loss_holds_com_fail_act_t_then_returns():
    """checkFailsafe: UserTakeoverAllowed::Auto with COM_FAIL_ACT_T > 0 starts the delay;
    getSelectedAction flies Hold until it runs out; notifyUser announces it."""
    r = Run(replace(P, nav_dll_act=2), mode=NavState.AUTO_MISSION)
    lost = replace(OK, gcs_lost=True)
    d = r.step(lost)
    assert (d.action, d.delayed_action) == (Action.HOLD, Action.RTL)
    assert "Failsafe activated: entering Hold for 5 seconds" in r.texts
    assert "GCS connection loss: switching to RTL in 5 seconds" in r.texts
    d = r.hold(lost, 4.5)
    assert d.action is Action.HOLD
    d = r.hold(lost, 0.8)
    assert (d.action, d.nav_state) == (Action.RTL, NavState.AUTO_RTL)
    assert "Failsafe activated" in r.texts


def test_gcs_loss_kept_after_link_returns_until_mode_change():
    """fromNavDllOrRclActParam: ClearCondition::OnModeChangeOrDisarm."""
    r = Run(replace(P, nav_dll_act=2, com_fail_act_t_s=0.0), mode=NavState.AUTO_LOITER)
    assert r.step(replace(OK, gcs_lost=True)).action is Action.RTL
    assert r.hold(OK, 2.0).action is Action.RTL            # link back: still returning
    d = r.step(OK, mode=NavState.AUTO_LOITER)              # the user asks for Hold
    assert (d.action, d.nav_state) == (Action.NONE, NavState.AUTO_LOITER)


def test_gcs_loss_ignored_when_landing_disarmed_or_excepted():
    """Failsafe::checkStateAndMode: dll_loss_ignored (AUTO_LAND, !armed, COM_DLL_EXCEPT)."""
    lost = replace(OK, gcs_lost=True)
    assert Run(replace(P, nav_dll_act=2), mode=NavState.AUTO_LAND).step(lost).action \
        is Action.NONE
    assert Run(replace(P, nav_dll_act=2), armed=False).step(lost).action is Action.NONE
    assert Run(replace(P, nav_dll_act=2, com_dll_except=4)).step(lost).action is Action.NONE
    assert Run(P).step(lost).action is Action.NONE          # NAV_DLL_ACT 0 (default): off


def test_gcs_loss_terminate_and_disarm():
    """fromNavDllOrRclActParam: 5 Terminate (never clears), 6 Disarm."""
    r = Run(replace(P, nav_dll_act=5), mode=NavState.AUTO_LOITER)
    assert r.step(replace(OK, gcs_lost=True)).action is Action.TERMINATE
    assert r.hold(OK, 1.0).action is Action.TERMINATE
    assert Run(replace(P, nav_dll_act=6)).step(replace(OK, gcs_lost=True)).action \
        is Action.DISARM


@pytest.mark.parametrize(("gf", "action"), [(0, Action.NONE), (1, Action.WARN),
                                            (2, Action.HOLD), (3, Action.RTL),
                                            (4, Action.TERMINATE), (5, Action.LAND)])
def test_geofence_gf_action(gf, action):
    """Failsafe::fromGfActParam (cannot be deferred; Hold only by mode switch, no delay)."""
    r = Run(replace(P, gf_action=gf, com_fail_act_t_s=0.0), mode=NavState.AUTO_LOITER)
    assert r.step(replace(OK, geofence_breached=True)).action is action


def test_geofence_hold_has_no_delay_and_is_kept_until_mode_change():
    """fromGfActParam Hold: AlwaysModeSwitchOnly (no COM_FAIL_ACT_T), OnModeChangeOrDisarm."""
    r = Run(replace(P, gf_action=2), mode=NavState.OFFBOARD)
    d = r.step(replace(OK, geofence_breached=True))
    assert (d.action, d.delayed_action) == (Action.HOLD, Action.NONE)
    assert r.hold(OK, 1.0).action is Action.HOLD
    assert r.step(OK, mode=NavState.OFFBOARD).action is Action.NONE     # re-selected mode


def test_geofence_mode_switch_while_breached_takes_over():
    """getSelectedAction: want_user_takeover_mode_switch with AlwaysModeSwitchOnly."""
    r = Run(replace(P, gf_action=2), mode=NavState.OFFBOARD)
    out = replace(OK, geofence_breached=True)
    r.step(out)
    d = r.step(out, mode=NavState.AUTO_RTL)
    assert d.action is Action.WARN and d.user_takeover and d.nav_state is NavState.AUTO_RTL


@pytest.mark.parametrize(("act", "critical", "emergency"), [
    (0, Action.WARN, Action.WARN), (2, Action.LAND, Action.LAND), (3, Action.RTL, Action.LAND)])
def test_battery_com_low_bat_act(act, critical, emergency):
    """Failsafe::fromBatteryWarningActParam: low warns; critical/emergency per COM_LOW_BAT_ACT."""
    r = Run(replace(P, com_low_bat_act=act, com_fail_act_t_s=0.0), mode=NavState.AUTO_LOITER)
    assert r.step(replace(OK, battery_warning=BatteryWarning.LOW)).action is Action.WARN
    assert "Low battery level, return advised" in r.texts
    d = r.step(replace(OK, battery_warning=BatteryWarning.CRITICAL))
    assert (d.action, d.cause) == (critical, Cause.BATTERY_CRITICAL)
    d = r.step(replace(OK, battery_warning=BatteryWarning.EMERGENCY))
    assert (d.action, d.cause) == (emergency, Cause.BATTERY_EMERGENCY)
    # notifyUser: an escalation names the action, the same action again only warns
    want = "Emergency battery level: switching to Land" if critical is Action.RTL \
        else "Emergency battery level, land immediately"
    assert want in r.texts


def test_battery_low_at_arming_does_not_act():
    """Failsafe::checkStateAndMode: only a warning worse than at arming acts."""
    r = Run(replace(P, com_low_bat_act=2, com_fail_act_t_s=0.0), armed=False,
            mode=NavState.AUTO_LOITER)
    crit = replace(OK, battery_warning=BatteryWarning.CRITICAL)
    r.step(crit)
    r.armed = True
    assert r.step(crit).action is Action.WARN
    assert r.step(replace(OK, battery_warning=BatteryWarning.EMERGENCY)).action is Action.LAND


def test_attitude_failure_disarms_early_terminates_later():
    """Failsafe::checkStateAndMode: fd_critical_failure -> Disarm within COM_SPOOLUP_TIME + 3 s
    of arming, else Terminate unless CBRK_FLIGHTTERM (default 121212: warn only)."""
    bad = replace(OK, attitude_failure=True)
    r = Run(replace(P, cbrk_flightterm=0), armed=False, mode=NavState.AUTO_TAKEOFF)
    r.armed = True
    r.step(OK)
    assert r.step(bad).action is Action.DISARM
    r = Run(replace(P, cbrk_flightterm=0), mode=NavState.OFFBOARD)
    d = r.step(bad)
    assert (d.action, d.nav_state) == (Action.TERMINATE, NavState.TERMINATION)
    assert r.hold(OK, 1.0).action is Action.TERMINATE     # Terminate never clears
    r.armed = False
    assert r.step(OK).action is Action.TERMINATE
    assert Run(P).step(bad).action is Action.WARN          # circuit breaker: warning only


def test_most_severe_action_wins():
    """getSelectedAction: the worst active action is selected (Action order)."""
    r = Run(replace(P, gf_action=2, com_low_bat_act=2, com_fail_act_t_s=0.0),
            mode=NavState.AUTO_LOITER)
    both = replace(OK, geofence_breached=True, battery_warning=BatteryWarning.CRITICAL)
    d = r.step(both)
    assert d.action is Action.LAND and Action.LAND > Action.RTL > Action.HOLD > Action.WARN


def test_already_returning_is_not_restarted():
    """getSelectedAction: "If already in RTL, do not go into RTL again" -> Warn."""
    r = Run(replace(P, nav_dll_act=2), mode=NavState.AUTO_RTL)
    assert r.step(replace(OK, gcs_lost=True)).action is Action.WARN


def test_actions_clear_on_disarm():
    """FailsafeBase::update: disarming removes OnModeChangeOrDisarm actions."""
    r = Run(replace(P, gf_action=3, com_fail_act_t_s=0.0), mode=NavState.OFFBOARD)
    r.step(replace(OK, geofence_breached=True))
    r.hold(OK, 0.5)
    r.armed = False
    r.step(OK)
    r.armed = True
    assert r.step(OK).action is Action.NONE


def test_heartbeat_severity_texts():
    """notifyUser: mavlink_log_critical "Failsafe activated" at MAV_SEVERITY_CRITICAL."""
    r = Run(replace(P, com_obl_rc_act=4))
    d = r.step(replace(OK, offboard_lost=True))
    assert {(n.severity, n.text) for n in d.notices} == {
        (mav.MAV_SEVERITY_CRITICAL, "Failsafe activated"),
        (mav.MAV_SEVERITY_CRITICAL, "Failsafe activated: switching to Land")}
    assert r.step(replace(OK, offboard_lost=True)).notices == ()     # announced once


def test_battery_warning_thresholds_and_latch():
    """Battery::determineWarning (BAT_*_THR) and BatteryChecks: only worse while armed."""
    thr = BatteryThresholds()
    assert [battery_warning(x, thr) for x in (0.5, 0.14, 0.06, 0.04, float("nan"))] == [
        BatteryWarning.NONE, BatteryWarning.LOW, BatteryWarning.CRITICAL,
        BatteryWarning.EMERGENCY, BatteryWarning.EMERGENCY]
    assert latch_battery_warning(BatteryWarning.CRITICAL, BatteryWarning.LOW, True) \
        is BatteryWarning.CRITICAL
    assert latch_battery_warning(BatteryWarning.CRITICAL, BatteryWarning.LOW, False) \
        is BatteryWarning.LOW


@pytest.mark.parametrize(("act", "after_delay", "nav"), [
    (0, Action.WARN, NavState.OFFBOARD),           # warning only: the user's mode goes on
    (1, Action.HOLD, NavState.AUTO_LOITER),
    (2, Action.LAND, NavState.AUTO_LAND),
    (3, Action.RTL, NavState.AUTO_RTL),
    (4, Action.TERMINATE, NavState.TERMINATION),
])
def test_motor_failure_com_act_fail_act(act, after_delay, nav):
    """Failsafe::checkStateAndMode: fd_motor_failure -> fromActuatorFailureActParam
    (COM_ACT_FAIL_ACT); Land/RTL are deferred by COM_FAIL_ACT_T in Hold first."""
    r = Run(replace(P, com_act_fail_act=act))
    failed = replace(OK, motor_failure=True)
    d = r.step(failed)
    if after_delay in (Action.LAND, Action.RTL):
        assert d.action is Action.HOLD and d.delayed_action is after_delay
    d = r.hold(failed, P.com_fail_act_t_s + 0.5)
    assert d.action is after_delay and d.nav_state is nav
    assert d.in_failsafe is (after_delay not in (Action.NONE, Action.WARN))


def test_params_from_lookup():
    values = {"NAV_DLL_ACT": 2.0, "NAV_RCL_ACT": 2.0, "COM_DLL_EXCEPT": 0.0, "GF_ACTION": 3.0,
              "COM_LOW_BAT_ACT": 3.0, "COM_OBL_RC_ACT": 4.0, "COM_FAIL_ACT_T": 2.5,
              "COM_SPOOLUP_TIME": 1.0, "CBRK_FLIGHTTERM": 0.0, "COM_ACT_FAIL_ACT": 3.0}
    p = FailsafeParams.from_lookup(values.__getitem__)
    assert (p.nav_dll_act, p.gf_action, p.com_obl_rc_act, p.com_fail_act_t_s) == (2, 3, 4, 2.5)
    assert p.com_act_fail_act == 3
    assert isinstance(p.nav_dll_act, int)


def test_quiet_shortcut_decides_as_the_full_update():
    """The skipped quiet update (nothing failing, same inputs) gives what the full
    FailsafeBase::update gives, over a script of conditions coming and going."""
    script = ([OK] * 20 + [replace(OK, gcs_lost=True)] * 70 + [OK] * 30
              + [replace(OK, geofence_breached=True)] * 5 + [OK] * 20
              + [replace(OK, battery_warning=BatteryWarning.LOW)] * 10)
    params = replace(P, nav_dll_act=2, gf_action=3)

    def run(shortcut: bool) -> list[tuple[Action, NavState, tuple[str, ...]]]:
        mem, out = FailsafeMemory(), []
        for i, flags in enumerate(script):
            if not shortcut:
                mem = replace(mem, quiet=None)
            mode_change = i == 125                       # the user re-selects the mode
            mem, d = update(mem, 10.0 + 0.1 * i, VehicleState(True, NavState.AUTO_LOITER),
                            flags, params, mode_change)
            out.append((d.action, d.nav_state, tuple(n.text for n in d.notices)))
        return out

    fast, full = run(True), run(False)
    assert fast == full
    assert {a for a, _, _ in fast} >= {Action.NONE, Action.HOLD, Action.RTL, Action.WARN}
