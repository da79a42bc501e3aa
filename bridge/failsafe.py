"""PX4's failsafe state machine (commander/failsafe/framework.cpp + failsafe.cpp), pure.

    FailsafeFlags (conditions) + VehicleState (armed, user's mode) + FailsafeParams
      -> _checks (Failsafe::checkStateAndMode): one ActionOptions per condition that applies
      -> FailsafeMemory (active actions, Hold delay, user takeover) carried from tick to tick
      -> Decision: the selected action, the nav state to fly, the STATUSTEXTs to announce

``update(memory, t_s, state, flags, params)`` is ``FailsafeBase::update``: actions are ordered
by severity (``Action``, as PX4's enum: later = more severe), the most severe active action
wins, an action that cannot run falls back down PX4's chain (Hold -> RTL -> Land -> Descend ->
Terminate), ``COM_FAIL_ACT_T`` holds first for actions that allow it, a mode change by the user
takes over where allowed, and each action clears by its ``Clear`` rule (most are kept until the
user changes mode or disarms). Nothing fires while disarmed (``getSelectedAction``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, fields, replace
from enum import Enum, IntEnum
from typing import Any

from pymavlink.dialects.v20 import common as mav


class Action(IntEnum):
    """``FailsafeBase::Action``: later members take precedence."""

    NONE = 0
    WARN = 1
    FALLBACK_POSCTRL = 2
    FALLBACK_ALTCTRL = 3
    FALLBACK_STAB = 4
    HOLD = 5
    RTL = 6
    LAND = 7
    DESCEND = 8
    DISARM = 9
    TERMINATE = 10

    @property
    def label(self) -> str:
        """``FailsafeBase::actionStr``."""
        return _ACTION_LABEL[self]


_ACTION_LABEL = {
    Action.NONE: "None", Action.WARN: "Warn", Action.FALLBACK_POSCTRL: "Fallback to PosCtrl",
    Action.FALLBACK_ALTCTRL: "Fallback to AltCtrl", Action.FALLBACK_STAB: "Fallback to Stabilized",
    Action.HOLD: "Hold", Action.RTL: "RTL", Action.LAND: "Land", Action.DESCEND: "Descend",
    Action.DISARM: "Disarm", Action.TERMINATE: "Terminate",
}
_FALLBACKS = (Action.FALLBACK_POSCTRL, Action.FALLBACK_ALTCTRL, Action.FALLBACK_STAB)
_TAKEOVER_ACTIONS = (Action.HOLD, Action.RTL, Action.LAND, Action.DESCEND)


class Clear(Enum):
    """``FailsafeBase::ClearCondition``."""

    WHEN_CONDITION_CLEARS = "when the condition clears"
    ON_MODE_CHANGE_OR_DISARM = "after the condition cleared, on a mode change or disarm"
    ON_DISARM = "after the condition cleared, on disarm"
    NEVER = "never (reboot)"


class Cause(Enum):
    """``FailsafeBase::Cause`` with the event text PX4 names it by."""

    GENERIC = ""
    MANUAL_CONTROL_LOSS = "Manual control loss"
    GCS_CONNECTION_LOSS = "GCS connection loss"
    BATTERY_LOW = "Low battery level"
    BATTERY_CRITICAL = "Critical battery level"
    BATTERY_EMERGENCY = "Emergency battery level"
    REMAINING_FLIGHT_TIME_LOW = "Remaining flight time low"


class Takeover(IntEnum):
    """``UserTakeoverAllowed``, ordered from least to most restrictive."""

    ALWAYS = 0
    ALWAYS_MODE_SWITCH_ONLY = 1
    AUTO = 2
    NEVER = 3


class NavState(IntEnum):
    """PX4 ``vehicle_status_s::NAVIGATION_STATE_*``."""

    MANUAL = 0
    ALTCTL = 1
    POSCTL = 2
    AUTO_MISSION = 3
    AUTO_LOITER = 4
    AUTO_RTL = 5
    ACRO = 10
    DESCEND = 12
    TERMINATION = 13
    OFFBOARD = 14
    STAB = 15
    AUTO_TAKEOFF = 17
    AUTO_LAND = 18
    AUTO_PRECLAND = 20


class BatteryWarning(IntEnum):
    """PX4 ``battery_status_s::BATTERY_WARNING_*`` (= MAV_BATTERY_CHARGE_STATE - 1)."""

    NONE = 0
    LOW = 1
    CRITICAL = 2
    EMERGENCY = 3
    FAILED = 4


class Req(Enum):
    """What a mode needs (``failsafe_flags_s::mode_req_*``)."""

    ATTITUDE = "attitude"
    LOCAL_POSITION = "local position"
    LOCAL_ALT = "local altitude"
    GLOBAL_POSITION = "global position"
    HOME = "home position"
    MISSION = "mission"
    OFFBOARD_SIGNAL = "offboard signal"


# commander/ModeUtil/mode_requirements.cpp (the requirements that can fail on this vehicle)
_A, _LP, _LA, _GP, _H = Req.ATTITUDE, Req.LOCAL_POSITION, Req.LOCAL_ALT, Req.GLOBAL_POSITION, \
    Req.HOME
MODE_REQUIREMENTS: dict[NavState, frozenset[Req]] = {
    NavState.MANUAL: frozenset(),
    NavState.STAB: frozenset({_A}),
    NavState.ACRO: frozenset(),
    NavState.ALTCTL: frozenset({_A, _LA}),
    NavState.POSCTL: frozenset({_A, _LA, _LP}),
    NavState.AUTO_MISSION: frozenset({_A, _LA, _LP, _GP, Req.MISSION}),
    NavState.AUTO_LOITER: frozenset({_A, _LA, _LP, _GP}),
    NavState.AUTO_RTL: frozenset({_A, _LA, _LP, _GP, _H}),
    NavState.AUTO_TAKEOFF: frozenset({_A, _LA, _LP}),
    NavState.AUTO_LAND: frozenset({_A, _LA, _LP}),
    NavState.AUTO_PRECLAND: frozenset({_A, _LA, _LP}),
    NavState.DESCEND: frozenset({_A}),
    NavState.TERMINATION: frozenset(),
    NavState.OFFBOARD: frozenset({_A, Req.OFFBOARD_SIGNAL}),
}


@dataclass(frozen=True, slots=True)
class FailsafeFlags:
    """The conditions (PX4 ``failsafe_flags_s``) this vehicle can raise."""

    offboard_lost: bool = False
    gcs_lost: bool = False
    geofence_breached: bool = False
    battery_warning: BatteryWarning = BatteryWarning.NONE
    attitude_failure: bool = False          # fd_critical_failure (FailureDetector roll/pitch)
    motor_failure: bool = False             # fd_motor_failure (bridge.rotor_failure)
    manual_control_lost: bool = True        # no RC or joystick on this vehicle
    home_invalid: bool = False
    mission_missing: bool = False
    attitude_invalid: bool = False
    local_position_invalid: bool = False
    local_alt_invalid: bool = False
    global_position_invalid: bool = False

    def unmet(self) -> frozenset[Req]:
        """The requirements these conditions leave unmet."""
        bad = ((self.attitude_invalid, Req.ATTITUDE),
               (self.local_position_invalid, Req.LOCAL_POSITION),
               (self.local_alt_invalid, Req.LOCAL_ALT),
               (self.global_position_invalid, Req.GLOBAL_POSITION),
               (self.home_invalid, Req.HOME), (self.mission_missing, Req.MISSION),
               (self.offboard_lost, Req.OFFBOARD_SIGNAL))
        return frozenset(r for failed, r in bad if failed)


def mode_can_run(flags: FailsafeFlags, mode: NavState) -> bool:
    """``FailsafeBase::modeCanRun``."""
    return not (MODE_REQUIREMENTS.get(mode, frozenset()) & flags.unmet())


@dataclass(frozen=True, slots=True)
class VehicleState:
    """``FailsafeBase::State``: armed, the mode the user asked for."""

    armed: bool
    user_mode: NavState
    mission_finished: bool = False


@dataclass(frozen=True, slots=True)
class FailsafeParams:
    """The PX4 parameters the failsafe reads (PX4 names and defaults, commander_params.yaml,
    failure_detector_params, circuit_breaker_params)."""

    nav_dll_act: int = 0          # NAV_DLL_ACT: 0 off, 1 Hold, 2 RTL, 3 Land, 5 Terminate, 6 Disarm
    nav_rcl_act: int = 2          # NAV_RCL_ACT: the fallback when manual control is missing
    com_dll_except: int = 0       # COM_DLL_EXCEPT: bit 0 mission, 1 auto modes, 2 offboard
    gf_action: int = 2            # GF_ACTION: 0 none, 1 warn, 2 Hold, 3 RTL, 4 Terminate, 5 Land
    com_low_bat_act: int = 0      # COM_LOW_BAT_ACT: 0 warn, 2 Land, 3 RTL then Land
    com_obl_rc_act: int = 0       # COM_OBL_RC_ACT: 0 Pos, 1 Alt, 2 Stab, 3 RTL, 4 Land, 5 Hold,
    #                               6 Terminate, 7 Disarm
    com_fail_act_t_s: float = 5.0  # COM_FAIL_ACT_T [s]: Hold this long before the action
    com_spoolup_time_s: float = 1.0  # COM_SPOOLUP_TIME [s]
    cbrk_flightterm: int = 121212  # CBRK_FLIGHTTERM: 121212 = termination disabled (warn only)
    com_act_fail_act: int = 2     # COM_ACT_FAIL_ACT: 0 warn, 1 Hold, 2 Land, 3 RTL, 4 Terminate

    @classmethod
    def from_lookup(cls, get: Callable[[str], float]) -> FailsafeParams:
        """Read each field from a parameter store by its PX4 name (``get("NAV_DLL_ACT")``)."""
        return cls.from_values(*(get(name) for name in PARAM_NAMES))

    @classmethod
    def from_values(cls, *values: float) -> FailsafeParams:
        """From the values of ``PARAM_NAMES`` in order (integers where PX4's are)."""
        kinds = {f.name: int if isinstance(f.default, int) else float for f in fields(cls)}
        typed: dict[str, Any] = {fld: kinds[fld](v)
                                 for fld, v in zip(PARAM_NAMES.values(), values, strict=True)}
        return cls(**typed)


PARAM_NAMES: dict[str, str] = {
    "NAV_DLL_ACT": "nav_dll_act", "NAV_RCL_ACT": "nav_rcl_act", "COM_DLL_EXCEPT": "com_dll_except",
    "GF_ACTION": "gf_action", "COM_LOW_BAT_ACT": "com_low_bat_act",
    "COM_OBL_RC_ACT": "com_obl_rc_act", "COM_FAIL_ACT_T": "com_fail_act_t_s",
    "COM_SPOOLUP_TIME": "com_spoolup_time_s", "CBRK_FLIGHTTERM": "cbrk_flightterm",
    "COM_ACT_FAIL_ACT": "com_act_fail_act",
}
CBRK_FLIGHTTERM_KEY = 121212


@dataclass(frozen=True, slots=True)
class ActionOptions:
    """``FailsafeBase::ActionOptions``: what a condition asks for and how it clears."""

    action: Action = Action.NONE
    clear: Clear = Clear.WHEN_CONDITION_CLEARS
    cause: Cause = Cause.GENERIC
    takeover: Takeover = Takeover.AUTO
    can_be_deferred: bool = True


class Check(Enum):
    """The callers of ``checkFailsafe`` (PX4 caller ids)."""

    MANUAL_CONTROL_LOSS = "manual control loss"
    GCS_CONNECTION_LOSS = "GCS connection loss"
    GEOFENCE = "geofence"
    BATTERY_LOW = "battery low"
    BATTERY_CRITICAL = "battery critical"
    BATTERY_EMERGENCY = "battery emergency"
    ATTITUDE_FAILURE = "attitude failure"
    MOTOR_FAILURE = "motor failure"
    MODE_FALLBACK = "mode fallback"


@dataclass(frozen=True, slots=True)
class ActiveAction:
    """One entry of PX4's ``_actions`` array."""

    check: Check
    options: ActionOptions
    state_failure: bool = True


@dataclass(frozen=True, slots=True)
class Notice:
    """A STATUSTEXT to send: MAV_SEVERITY and text."""

    severity: int
    text: str


@dataclass(frozen=True, slots=True)
class FailsafeMemory:
    """Everything ``FailsafeBase``/``Failsafe`` keep between updates."""

    actions: tuple[ActiveAction, ...] = ()
    failing: frozenset[Check] = frozenset()        # the checks that failed at the last update
    last_t_s: float | None = None
    last_armed: bool = False
    last_user_mode: NavState = NavState.AUTO_LOITER
    selected: Action = Action.NONE
    user_takeover: bool = False
    delay_s: float = 0.0                          # _current_delay: Hold this long, then act
    start_delay_s: float | None = None            # _current_start_delay (None = COM_FAIL_ACT_T)
    armed_t_s: float | None = None
    was_armed: bool = False
    rc_lost_at_arming: bool = False
    battery_warning_at_arming: BatteryWarning = BatteryWarning.NONE
    quiet: Decision | None = None                 # the last decision, when all was quiet
    quiet_inputs: tuple[VehicleState, FailsafeFlags, FailsafeParams] | None = None


@dataclass(frozen=True, slots=True)
class Decision:
    """What the commander does now.

    Attributes
    ----------
    action : Action
        The selected action (``FailsafeBase::selectedAction``).
    nav_state : NavState
        The mode to fly (``modeFromAction``; TERMINATION on Terminate).
    user_mode : NavState
        The user's intended mode, updated on a stick takeover (unchanged otherwise).
    in_failsafe : bool
        ``inFailsafe()``: an action other than None/Warn (HEARTBEAT MAV_STATE_CRITICAL).
    """

    action: Action
    delayed_action: Action
    cause: Cause
    nav_state: NavState
    user_mode: NavState
    delay_s: float
    in_failsafe: bool
    user_takeover: bool
    notices: tuple[Notice, ...] = field(default=())


# ---------------------------------------------------------------- parameter -> action mapping
def from_nav_dll_or_rcl_act(value: int) -> ActionOptions:
    """``Failsafe::fromNavDllOrRclActParam``."""
    table = {
        1: ActionOptions(Action.HOLD, Clear.ON_MODE_CHANGE_OR_DISARM),
        2: ActionOptions(Action.RTL, Clear.ON_MODE_CHANGE_OR_DISARM),
        3: ActionOptions(Action.LAND, Clear.ON_MODE_CHANGE_OR_DISARM),
        5: ActionOptions(Action.TERMINATE, Clear.NEVER, takeover=Takeover.NEVER),
        6: ActionOptions(Action.DISARM, takeover=Takeover.NEVER),
    }
    return table.get(value, ActionOptions(Action.NONE))


def from_gf_act(value: int) -> ActionOptions:
    """``Failsafe::fromGfActParam`` (unknown values warn, as PX4's default branch)."""
    table = {
        0: ActionOptions(Action.NONE),
        2: ActionOptions(Action.HOLD, Clear.ON_MODE_CHANGE_OR_DISARM,
                         takeover=Takeover.ALWAYS_MODE_SWITCH_ONLY),
        3: ActionOptions(Action.RTL, Clear.ON_MODE_CHANGE_OR_DISARM),
        4: ActionOptions(Action.TERMINATE, Clear.NEVER, takeover=Takeover.NEVER),
        5: ActionOptions(Action.LAND, Clear.ON_MODE_CHANGE_OR_DISARM),
    }
    return table.get(value, ActionOptions(Action.WARN))


_ACTUATOR_FAILURE = {  # Failsafe::fromActuatorFailureActParam (default: Warn)
    1: ActionOptions(Action.HOLD), 2: ActionOptions(Action.LAND, Clear.ON_MODE_CHANGE_OR_DISARM),
    3: ActionOptions(Action.RTL, Clear.ON_MODE_CHANGE_OR_DISARM),
    4: ActionOptions(Action.TERMINATE, Clear.NEVER)}
_BATTERY_CAUSE = {BatteryWarning.LOW: Cause.BATTERY_LOW,
                  BatteryWarning.CRITICAL: Cause.BATTERY_CRITICAL,
                  BatteryWarning.EMERGENCY: Cause.BATTERY_EMERGENCY}
# COM_LOW_BAT_ACT -> (action at critical, action at emergency); 1 (Return) is deprecated
_LOW_BAT_ACTIONS = {0: (Action.WARN, Action.WARN), 1: (Action.RTL, Action.RTL),
                    2: (Action.LAND, Action.LAND), 3: (Action.RTL, Action.LAND)}


def from_battery_warning_act(value: int, warning: BatteryWarning) -> ActionOptions:
    """``Failsafe::fromBatteryWarningActParam``: low warns, the others by COM_LOW_BAT_ACT."""
    cause = _BATTERY_CAUSE.get(warning)
    if cause is None:
        return ActionOptions(Action.NONE)
    critical, emergency = _LOW_BAT_ACTIONS.get(value, (Action.WARN, Action.WARN))
    action = {BatteryWarning.LOW: Action.WARN, BatteryWarning.CRITICAL: critical,
              BatteryWarning.EMERGENCY: emergency}[warning]
    return ActionOptions(action, cause=cause)


# COM_OBL_RC_ACT -> (action, the mode the fallback assumes)
_OFFBOARD_LOSS = {
    0: (Action.FALLBACK_POSCTRL, NavState.POSCTL), 1: (Action.FALLBACK_ALTCTRL, NavState.ALTCTL),
    2: (Action.FALLBACK_STAB, NavState.STAB), 3: (Action.RTL, NavState.AUTO_RTL),
    4: (Action.LAND, NavState.AUTO_LAND), 5: (Action.HOLD, NavState.AUTO_LOITER),
    6: (Action.TERMINATE, NavState.TERMINATION),
}


def from_offboard_loss_act(value: int, user_mode: NavState) -> tuple[Action, NavState]:
    """``Failsafe::fromOffboardLossActParam`` (unknown values = Position mode, 7 = Disarm)."""
    if value == 7:
        return Action.DISARM, user_mode
    return _OFFBOARD_LOSS.get(value, _OFFBOARD_LOSS[0])


# COM_DLL_EXCEPT bits per user mode (Failsafe::isFailsafeIgnored)
_EXCEPT_BIT = {NavState.AUTO_MISSION: 1, NavState.AUTO_LOITER: 2, NavState.AUTO_TAKEOFF: 2,
               NavState.AUTO_LAND: 2, NavState.AUTO_RTL: 2, NavState.DESCEND: 2,
               NavState.AUTO_PRECLAND: 2, NavState.OFFBOARD: 4}


def is_failsafe_ignored(user_mode: NavState, exception_mask: int) -> bool:
    """``Failsafe::isFailsafeIgnored``."""
    return bool(exception_mask & _EXCEPT_BIT.get(user_mode, 0))


def mode_from_action(action: Action, user_mode: NavState) -> NavState:
    """``FailsafeBase::modeFromAction``."""
    return {Action.FALLBACK_POSCTRL: NavState.POSCTL, Action.FALLBACK_ALTCTRL: NavState.ALTCTL,
            Action.FALLBACK_STAB: NavState.STAB, Action.HOLD: NavState.AUTO_LOITER,
            Action.RTL: NavState.AUTO_RTL, Action.LAND: NavState.AUTO_LAND,
            Action.DESCEND: NavState.DESCEND}.get(action, user_mode)


def check_mode_fallback(flags: FailsafeFlags, user_mode: NavState, params: FailsafeParams
                        ) -> Action:
    """``Failsafe::checkModeFallback``: offboard loss, then modes that cannot run."""
    action = Action.NONE
    mode = user_mode
    if flags.offboard_lost and Req.OFFBOARD_SIGNAL in MODE_REQUIREMENTS.get(mode, frozenset()):
        action, mode = from_offboard_loss_act(params.com_obl_rc_act, mode)
        if action is Action.DISARM:
            return action
    if mode is NavState.POSCTL and not mode_can_run(flags, mode):
        action, mode = Action.FALLBACK_ALTCTRL, NavState.ALTCTL
    if mode is NavState.ALTCTL and not mode_can_run(flags, mode):
        action, mode = Action.FALLBACK_STAB, NavState.STAB
    if flags.manual_control_lost and action in _FALLBACKS:
        action = from_nav_dll_or_rcl_act(params.nav_rcl_act).action
    if not mode_can_run(flags, mode):
        action = Action.RTL
    return action


# ---------------------------------------------------------------- the state machine
@dataclass(slots=True)
class _Work:
    """The mutable working copy of one update (never leaves ``update``)."""

    actions: list[ActiveAction]
    activated: set[Check]
    failing: set[Check]
    delay_s: float
    start_delay_s: float
    user_takeover: bool
    pending_cause: Cause | None = None


def _checks(t_s: float, state: VehicleState, flags: FailsafeFlags, params: FailsafeParams,
            mem: FailsafeMemory) -> list[tuple[Check, bool, ActionOptions]]:
    """``Failsafe::checkStateAndMode``: (check, failing, options) for each check that applies."""
    out: list[tuple[Check, bool, ActionOptions]] = []
    mode = state.user_mode
    rc_loss_ignored = mem.rc_lost_at_arming
    if not rc_loss_ignored:
        out.append((Check.MANUAL_CONTROL_LOSS, flags.manual_control_lost,
                    replace(from_nav_dll_or_rcl_act(params.nav_rcl_act),
                            cause=Cause.MANUAL_CONTROL_LOSS)))
    dll_ignored = (is_failsafe_ignored(mode, params.com_dll_except) or not state.armed
                   or mode in (NavState.AUTO_LAND, NavState.AUTO_PRECLAND))
    if params.nav_dll_act != 0 and not dll_ignored:
        out.append((Check.GCS_CONNECTION_LOSS, flags.gcs_lost,
                    replace(from_nav_dll_or_rcl_act(params.nav_dll_act),
                            cause=Cause.GCS_CONNECTION_LOSS)))
    out.append((Check.GEOFENCE, flags.geofence_breached,
                replace(from_gf_act(params.gf_action), can_be_deferred=False)))
    worse = flags.battery_warning > mem.battery_warning_at_arming
    bat_act = params.com_low_bat_act if worse else 0
    battery_check = {BatteryWarning.LOW: Check.BATTERY_LOW,
                     BatteryWarning.CRITICAL: Check.BATTERY_CRITICAL,
                     BatteryWarning.EMERGENCY: Check.BATTERY_EMERGENCY}.get(flags.battery_warning)
    if battery_check is not None:
        out.append((battery_check, True,
                    from_battery_warning_act(bat_act, flags.battery_warning)))
    early = mem.armed_t_s is not None and t_s < mem.armed_t_s + params.com_spoolup_time_s + 3.0
    if early:
        fd = ActionOptions(Action.DISARM, can_be_deferred=False)
    elif params.cbrk_flightterm != CBRK_FLIGHTTERM_KEY:
        fd = ActionOptions(Action.TERMINATE, can_be_deferred=False)
    else:
        fd = ActionOptions(Action.WARN)
    out.append((Check.ATTITUDE_FAILURE, flags.attitude_failure, fd))
    out.append((Check.MOTOR_FAILURE, flags.motor_failure,
                _ACTUATOR_FAILURE.get(params.com_act_fail_act, ActionOptions(Action.WARN))))
    fallback = check_mode_fallback(flags, mode, params)
    out.append((Check.MODE_FALLBACK, fallback is not Action.NONE,
                ActionOptions(fallback, takeover=Takeover.ALWAYS, can_be_deferred=False)))
    return out


def _remove_action(a: ActiveAction) -> ActiveAction | None:
    """``FailsafeBase::removeAction``: gone if it clears with its condition, else flagged."""
    if a.options.clear is Clear.WHEN_CONDITION_CLEARS:
        return None
    return replace(a, state_failure=False)


def _remove_by(actions: list[ActiveAction], clear: Clear) -> list[ActiveAction]:
    """``FailsafeBase::removeActions``: drop the cleared-condition actions with rule ``clear``."""
    return [a for a in actions if a.state_failure or a.options.clear is not clear]


def _check_failsafe(w: _Work, check: Check, last_failure: bool, failure: bool,
                    options: ActionOptions, params: FailsafeParams) -> None:
    """``FailsafeBase::checkFailsafe``."""
    w.activated.add(check)
    if failure:
        w.failing.add(check)
    idx = next((i for i, a in enumerate(w.actions) if a.check is check), None)
    if failure:
        if idx is not None:
            a = w.actions[idx]
            w.actions[idx] = replace(a, state_failure=True,
                                     options=replace(a.options, action=options.action))
            return
        opts = options
        if opts.takeover is Takeover.AUTO:
            if params.com_fail_act_t_s > 0.1:
                if opts.action is not Action.WARN and w.delay_s == 0.0:
                    w.delay_s = w.start_delay_s
                opts = replace(opts, takeover=Takeover.ALWAYS)
            else:
                opts = replace(opts, takeover=Takeover.ALWAYS_MODE_SWITCH_ONLY)
        w.actions.append(ActiveAction(check, opts))
        if opts.action is not Action.NONE:
            w.pending_cause = opts.cause
        if opts.action >= Action.HOLD:
            w.user_takeover = False
    elif last_failure and idx is not None:
        kept = _remove_action(w.actions[idx])
        if kept is None:
            del w.actions[idx]
        else:
            w.actions[idx] = kept


def update(mem: FailsafeMemory, t_s: float, state: VehicleState, flags: FailsafeFlags,
           params: FailsafeParams, user_mode_updated: bool = False
           ) -> tuple[FailsafeMemory, Decision]:
    """One ``FailsafeBase::update``.

    Parameters
    ----------
    mem : FailsafeMemory
        The memory returned by the previous update (``FailsafeMemory()`` at boot).
    t_s : float
        Vehicle time [s].
    state : VehicleState
        Armed and the user's intended mode.
    flags : FailsafeFlags
        The conditions now.
    params : FailsafeParams
        The parameters now.
    user_mode_updated : bool
        The user set a mode this tick (even the same one): a takeover request.

    Returns
    -------
    (FailsafeMemory, Decision)
    """
    if mem.quiet is not None and _quiet(mem, state, flags, params, user_mode_updated):
        return mem, mem.quiet              # (a stale last_t_s only moves timers at rest)
    dt = 0.0 if mem.last_t_s is None else max(0.0, t_s - mem.last_t_s)
    start_delay = params.com_fail_act_t_s if mem.start_delay_s is None else mem.start_delay_s
    w = _Work(list(mem.actions), set(), set(), mem.delay_s, start_delay, mem.user_takeover)
    if state.armed != mem.last_armed:                              # arming or disarming
        w.actions = _remove_by(_remove_by(w.actions, Clear.ON_DISARM),
                               Clear.ON_MODE_CHANGE_OR_DISARM)
        w.user_takeover = False
    user_mode_updated = user_mode_updated or mem.last_user_mode is not state.user_mode
    if user_mode_updated or w.user_takeover:
        w.actions = _remove_by(w.actions, Clear.ON_MODE_CHANGE_OR_DISARM)
    w.delay_s = max(0.0, w.delay_s - dt)                          # updateDelay

    mem = _update_arming(mem, t_s, state.armed, flags)            # Failsafe::updateArmingState
    for check, failure, options in _checks(t_s, state, flags, params, mem):
        _check_failsafe(w, check, check in mem.failing, failure, options, params)
    kept: list[ActiveAction] = []                                  # removeNonActivatedActions
    for a in w.actions:
        still = a if a.check in w.activated else _remove_action(a)
        if still is not None:
            kept.append(still)
    w.actions = kept
    if mem.selected > Action.HOLD or not mode_can_run(flags, NavState.AUTO_LOITER) \
            or w.user_takeover:                                    # clearDelayIfNeeded
        w.delay_s = 0.0

    decision = _select(w, mem, state, flags, params, user_mode_updated)
    if decision.delayed_action is not Action.NONE:                 # updateStartDelay
        w.start_delay_s = max(0.0, w.start_delay_s - dt)
    else:
        w.start_delay_s = min(params.com_fail_act_t_s, w.start_delay_s + dt / 4.0)
    if decision.action > mem.selected:
        notices = announce(decision.action, decision.delayed_action, decision.cause, w.delay_s)
    elif w.pending_cause is not None:
        notices = announce(Action.WARN, Action.NONE, w.pending_cause, w.delay_s)
    else:
        notices = ()
    decision = replace(decision, delay_s=w.delay_s, notices=notices)
    quiet = not w.actions and not w.failing and decision.action is Action.NONE \
        and not decision.notices and not decision.user_takeover
    new_mem = replace(mem, actions=tuple(w.actions), failing=frozenset(w.failing),
                      last_t_s=t_s, last_armed=state.armed, last_user_mode=decision.user_mode,
                      selected=decision.action, user_takeover=decision.user_takeover,
                      delay_s=w.delay_s, start_delay_s=w.start_delay_s,
                      quiet=decision if quiet else None,
                      quiet_inputs=(state, flags, params) if quiet else None)
    return new_mem, decision


def _quiet(mem: FailsafeMemory, state: VehicleState, flags: FailsafeFlags,
           params: FailsafeParams, user_mode_updated: bool) -> bool:
    """Nothing failed, nothing is active and the inputs are those of the last update: the
    update would give the same None decision again (its timers are at rest), so skip it."""
    return mem.quiet is not None and not user_mode_updated and mem.delay_s == 0.0 \
        and mem.start_delay_s == params.com_fail_act_t_s \
        and mem.quiet_inputs == (state, flags, params)


def _update_arming(mem: FailsafeMemory, t_s: float, armed: bool, flags: FailsafeFlags
                   ) -> FailsafeMemory:
    """``Failsafe::updateArmingState``."""
    if not mem.was_armed and armed:
        return replace(mem, armed_t_s=t_s, was_armed=True,
                       rc_lost_at_arming=flags.manual_control_lost,
                       battery_warning_at_arming=flags.battery_warning)
    if not armed:
        return replace(mem, armed_t_s=None, was_armed=False,
                       rc_lost_at_arming=flags.manual_control_lost)
    return mem


def _select(w: _Work, mem: FailsafeMemory, state: VehicleState, flags: FailsafeFlags,
            params: FailsafeParams, user_mode_updated: bool) -> Decision:
    """``FailsafeBase::getSelectedAction`` (no deferral, no stick takeover: no RC here)."""
    user_mode = state.user_mode
    if user_mode is NavState.TERMINATION or mem.selected is Action.TERMINATE:
        return _decision(Action.TERMINATE, Action.NONE, Cause.GENERIC, user_mode, False)
    if not state.armed:
        return _decision(Action.NONE, Action.NONE, Cause.GENERIC, user_mode, False)
    selected, cause, allow = Action.NONE, Cause.GENERIC, Takeover.ALWAYS
    for a in w.actions:
        if a.options.action is Action.NONE:
            continue
        allow = max(allow, a.options.takeover)
        if a.options.action > selected:
            selected, cause = a.options.action, a.options.cause
    delayed = Action.NONE
    can_delay = selected not in (Action.NONE, Action.WARN, Action.DISARM, Action.TERMINATE,
                                 Action.HOLD)
    if w.delay_s > 0.0 and not w.user_takeover and allow <= Takeover.ALWAYS_MODE_SWITCH_ONLY \
            and can_delay:
        delayed, selected, allow = selected, Action.HOLD, Takeover.ALWAYS_MODE_SWITCH_ONLY
    want_switch = user_mode_updated and mem.selected > Action.WARN
    allowed = (allow is Takeover.ALWAYS and (w.user_takeover or want_switch)) or \
        (allow is Takeover.ALWAYS_MODE_SWITCH_ONLY and (w.user_takeover or want_switch))
    takeover = False
    if selected in _TAKEOVER_ACTIONS and allowed:
        selected, takeover, delayed = Action.WARN, True, Action.NONE
        fallback = check_mode_fallback(flags, mode_from_action(selected, user_mode), params)
        if fallback > selected:
            selected = fallback
    selected, cause = _fall_back(selected, cause, flags)
    rerun = {NavState.AUTO_LAND: NavState.AUTO_LAND, NavState.AUTO_RTL: NavState.AUTO_RTL}
    if user_mode in rerun and Action.RTL in (selected, delayed) \
            and mode_can_run(flags, rerun[user_mode]):
        selected, delayed = Action.WARN, Action.NONE             # already landing/returning
    return _decision(selected, delayed, cause, user_mode, takeover)


_CHAIN = (  # Action, the mode it needs to run
    (Action.FALLBACK_POSCTRL, NavState.POSCTL), (Action.FALLBACK_ALTCTRL, NavState.ALTCTL),
    (Action.FALLBACK_STAB, NavState.STAB), (Action.HOLD, NavState.AUTO_LOITER),
    (Action.RTL, NavState.AUTO_RTL), (Action.LAND, NavState.AUTO_LAND),
    (Action.DESCEND, NavState.DESCEND),
)


def _fall_back(selected: Action, cause: Cause, flags: FailsafeFlags) -> tuple[Action, Cause]:
    """The switch/fallthrough of ``getSelectedAction``: the first action down the chain that
    can run, else Terminate (COM_POS_FS_ACT=0: Descend is allowed)."""
    start = next((i for i, (a, _) in enumerate(_CHAIN) if a is selected), None)
    if start is None:
        return selected, cause
    for action, mode in _CHAIN[start:]:
        if mode_can_run(flags, mode):
            return action, cause
        cause = Cause.GENERIC
    return Action.TERMINATE, Cause.GENERIC


def _decision(action: Action, delayed: Action, cause: Cause, user_mode: NavState,
              takeover: bool) -> Decision:
    nav = NavState.TERMINATION if action is Action.TERMINATE else mode_from_action(action,
                                                                                    user_mode)
    return Decision(action, delayed, cause, nav, user_mode, 0.0,
                    action not in (Action.NONE, Action.WARN), takeover)


# ---------------------------------------------------------------- announcements
_WARN_TEXT = {
    Cause.BATTERY_LOW: (mav.MAV_SEVERITY_WARNING, "Low battery level, return advised"),
    Cause.BATTERY_CRITICAL: (mav.MAV_SEVERITY_CRITICAL, "Critical battery level, land now"),
    Cause.BATTERY_EMERGENCY: (mav.MAV_SEVERITY_EMERGENCY,
                              "Emergency battery level, land immediately"),
    Cause.REMAINING_FLIGHT_TIME_LOW: (mav.MAV_SEVERITY_WARNING,
                                      "Low remaining flight time, return advised"),
}


def announce(action: Action, delayed: Action, cause: Cause, delay_s: float) -> tuple[Notice, ...]:
    """``FailsafeBase::notifyUser``: the event text, then PX4's ``mavlink_log_critical`` text.

    PX4 sends the first as a MAVLink EVENT (QGroundControl shows it); here both go out as
    STATUSTEXT.
    """
    crit = mav.MAV_SEVERITY_CRITICAL
    secs = int(delay_s + 0.5)
    if action is Action.HOLD and delayed is not Action.NONE:
        head = "Failsafe activated" if cause is Cause.GENERIC else cause.value
        return (Notice(crit, f"{head}: switching to {delayed.label} in {secs} seconds"),
                Notice(crit, f"Failsafe activated: entering Hold for {secs} seconds"))
    if action is Action.WARN:
        if cause is Cause.GENERIC:
            return (Notice(mav.MAV_SEVERITY_WARNING, "Failsafe warning:"),)
        sev, text = _WARN_TEXT.get(cause, (mav.MAV_SEVERITY_WARNING,
                                           f"Failsafe warning: {cause.value}"))
        return (Notice(sev, text),)
    if cause is Cause.GENERIC:
        if action in (Action.DESCEND, Action.FALLBACK_ALTCTRL, Action.FALLBACK_STAB):
            event = f"Failsafe activated: Autopilot disengaged, switching to {action.label}"
        else:
            event = f"Failsafe activated: switching to {action.label}"
    else:
        event = f"{cause.value}: switching to {action.label}"
    return (Notice(crit, event), Notice(crit, "Failsafe activated"))
