"""The commander: arming, the nav state (flight mode), land detection and failsafes (PX4 commander).

    Command (arm, mode) + estimate + offboard status  ->  VehicleStatus

It owns ``armed``, ``mode``, ``landed`` and home; it is the only writer of them. Other owners
learn of a change through the listeners (``on_mode``, ``on_armed``, ``on_disarmed``) and ask for
a change through ``set_mode``/``request_mode``. Failsafe conditions plug in at ``failsafe``,
called once per position step in the tick's written order.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable

from pymavlink.dialects.v20 import common as mav

from bridge import failsafe, land_detector
from bridge.failsafe import Action, FailsafeFlags, FailsafeMemory, FailsafeParams, NavState
from bridge.land_detector import LandInput, LandState
from bridge.modes import (
    PREVENTS_ARMING,
    FlightMode,
    LandedState,
    Refusal,
    can_run,
    check_transition,
)
from bridge.params import ParamStore
from bridge.safety import Cached, SafetyMonitor
from bridge.topics import Outbox, VehicleStatus
from flightcore.stages import Estimate, PositionTarget

ModeListener = Callable[[FlightMode, PositionTarget | None], None]

# PX4 nav state <-> the mode this vehicle flies for it (no sticks: ALTCTL/STAB/DESCEND as LAND)
NAV_OF_MODE = {FlightMode.HOLD: NavState.AUTO_LOITER, FlightMode.TAKEOFF: NavState.AUTO_TAKEOFF,
               FlightMode.MISSION: NavState.AUTO_MISSION, FlightMode.RTL: NavState.AUTO_RTL,
               FlightMode.LAND: NavState.AUTO_LAND, FlightMode.OFFBOARD: NavState.OFFBOARD,
               FlightMode.POSCTL: NavState.POSCTL, FlightMode.TERMINATION: NavState.TERMINATION}
MODE_OF_NAV = {nav: mode for mode, nav in NAV_OF_MODE.items()} | {
    NavState.ALTCTL: FlightMode.LAND, NavState.STAB: FlightMode.LAND,
    NavState.DESCEND: FlightMode.LAND}


class Commander:
    """Arming state machine, mode switching and land detection of one vehicle.

    Parameters
    ----------
    params : ParamStore
        COM_* parameters are read at use.
    outbox, stats : the vehicle's outbox (STATUSTEXTs) and counters.
    clock : callable
        Vehicle time [s].
    estimate : callable
        The current estimate (home is where the vehicle arms on the ground).
    """

    def __init__(self, params: ParamStore, outbox: Outbox, stats: Counter[str], *,
                 clock: Callable[[], float], estimate: Callable[[], Estimate]) -> None:
        self.params = params
        self.out = outbox
        self.stats = stats
        self.clock = clock
        self.estimate = estimate
        self.mode = FlightMode.HOLD           # the nav state flown
        self.user_mode = FlightMode.HOLD      # what the user (or the navigator) asked for
        self._mode_set = False                # a mode was set since the last failsafe step
        self.safety = SafetyMonitor(params, outbox)     # the failsafe conditions
        self._fs_params = Cached(params, tuple(failsafe.PARAM_NAMES),
                                 FailsafeParams.from_values)
        self._land_params = Cached(params, tuple(land_detector.PARAM_NAMES),
                                   land_detector.LandDetectorParams.from_values)
        self.fs_memory = FailsafeMemory()
        self.fs_action = Action.NONE
        self.in_failsafe = False
        self._offboard_lost = False
        self.armed = False
        self.landed = LandedState.ON_GROUND
        self.ready = False                    # controller designed: arming allowed
        self.home_ned: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self.took_off = False
        self.armed_t = 0.0
        self.landed_t = 0.0
        self.land = LandState()               # PX4 land detector memory
        self.on_mode: list[ModeListener] = []
        self.on_armed: list[Callable[[], None]] = []
        self.on_disarmed: list[Callable[[], None]] = []

    def param(self, name: str) -> float:
        return self.params.get(name)

    def status(self) -> VehicleStatus:
        return VehicleStatus(self.armed, self.mode, self.landed, self.ready, self.home_ned)

    # ------------------------------------------------------------------ modes
    def set_mode(self, mode: FlightMode, hold: PositionTarget | None = None) -> None:
        """Enter ``mode`` as the user's intention (no checks); the listeners run its entry
        actions. A failsafe decides on the next step whether it flies (PX4 UserModeIntention)."""
        self.user_mode = mode
        self._mode_set = True
        self._fly(mode, hold)

    def _fly(self, mode: FlightMode, hold: PositionTarget | None = None) -> None:
        if mode is not self.mode:
            self.out.statustext(mav.MAV_SEVERITY_INFO, f"Mode: {mode.px4_name}")
        self.mode = mode
        for listener in self.on_mode:
            listener(mode, hold)

    def check_mode(self, mode: FlightMode, *, offboard_live: bool, mission_valid: bool
                   ) -> Refusal | None:
        """None when ``mode`` may be entered now, else why not (announced)."""
        refusal = check_transition(mode, armed=self.armed, offboard_live=offboard_live,
                                   mission_valid=mission_valid, home_valid=self.ready)
        if refusal is not None:
            self.out.statustext(mav.MAV_SEVERITY_WARNING,
                                f"{refusal.value}: {mode.px4_name} rejected")
        return refusal

    # ------------------------------------------------------------------ arming
    def arm(self, force: bool = False, *, offboard_live: bool = False,
            mission_valid: bool = False) -> str | None:
        """Arm; None when armed (or already), else the reason.

        As PX4's arming checks: not in a mode that prevents arming (LAND, RTL), and only when
        the selected mode can run (a mode may be selected disarmed without its requirements).
        """
        if self.armed:
            return None
        if not self.ready:
            self.out.statustext(mav.MAV_SEVERITY_WARNING, "Arming denied: controller initialising")
            return "initialising"
        if self.fs_action is Action.TERMINATE:
            self.out.statustext(mav.MAV_SEVERITY_CRITICAL, "Arming denied: flight terminated")
            return "terminated"
        if not force and self.mode in PREVENTS_ARMING:
            self.out.statustext(mav.MAV_SEVERITY_WARNING,
                                f"Arming denied: not in {self.mode.px4_name}")
            return "mode"
        refusal = can_run(self.mode, offboard_live=offboard_live, mission_valid=mission_valid,
                          home_valid=self.ready)
        if not force and refusal is not None:
            self.out.statustext(mav.MAV_SEVERITY_WARNING, f"Arming denied: {refusal.value}")
            return "mode not available"
        self.armed = True
        t = self.clock()
        self.took_off = self.landed is not LandedState.ON_GROUND
        self.armed_t = t
        self.landed_t = t
        if self.landed is LandedState.ON_GROUND:
            self.home_ned = self.estimate().pos_ned_m
        for listener in self.on_armed:
            listener()
        self.out.statustext(mav.MAV_SEVERITY_INFO, "Armed")
        return None

    def disarm(self, force: bool = False) -> str | None:
        """Disarm; refused in the air unless forced. Already disarmed is fine."""
        if not self.armed:
            return None
        if not force and self.landed is not LandedState.ON_GROUND:
            self.out.statustext(mav.MAV_SEVERITY_WARNING, "Disarming denied: in air")
            return "in air"
        self.force_disarm("Disarmed")
        return None

    def force_disarm(self, text: str) -> None:
        """Disarm now (landing, crash, forced), announcing ``text``."""
        self.armed = False
        for listener in self.on_disarmed:
            listener()
        self.out.statustext(mav.MAV_SEVERITY_INFO, text)
        # PX4 (UserModeIntention::onDisarm) leaves modes that prevent arming (LAND, RTL) on
        # disarm, back to the last user mode that allows it; we go to HOLD. Without this a
        # client that lands (or RTLs) cannot arm again: "Arming denied: not in AUTO.LAND".
        if self.mode in (FlightMode.LAND, FlightMode.RTL, FlightMode.TAKEOFF):
            self.set_mode(FlightMode.HOLD)

    # ------------------------------------------------------------------ per position step
    def detect_landing(self, inp: LandInput, landing: bool) -> None:
        """PX4's multicopter land detector (bridge.land_detector) on ``inp``: landed -> in air
        as soon as it is not landed (takeoff), in air -> landed once it says so.
        ``landing``: the navigator is in a landing descent (EXTENDED_SYS_STATE LANDING)."""
        self.land = land_detector.update(self.land, inp, self._land_params.get())
        if self.landed is LandedState.ON_GROUND:
            if not self.land.landed:
                self.took_off = True
                self.landed = LandedState.IN_AIR
        elif self.land.landed:
            self.landed = LandedState.ON_GROUND
            self.landed_t = inp.t_s
            if self.armed:
                self.out.statustext(mav.MAV_SEVERITY_INFO, "Landing detected")
        if self.landed is not LandedState.ON_GROUND:
            if self.mode is FlightMode.TAKEOFF:
                self.landed = LandedState.TAKEOFF
            elif landing:
                self.landed = LandedState.LANDING
            else:
                self.landed = LandedState.IN_AIR

    def auto_disarm(self, t: float) -> None:
        """COM_DISARM_LAND after landing, COM_DISARM_PRFLT when armed without a takeoff."""
        if not self.armed or self.landed is not LandedState.ON_GROUND:
            return
        if self.took_off:
            delay = self.param("COM_DISARM_LAND")
            if delay >= 0.0 and t - self.landed_t >= delay:
                self.force_disarm("Disarmed by landing")
                if self.mode in (FlightMode.LAND, FlightMode.RTL, FlightMode.MISSION):
                    self.set_mode(FlightMode.HOLD)
        else:
            delay = self.param("COM_DISARM_PRFLT")
            if delay > 0.0 and t - self.armed_t >= delay:
                self.force_disarm("Disarmed: no takeoff")

    def failsafe(self, t: float, flags: FailsafeFlags) -> None:
        """The failsafe step (PX4 Commander + FailsafeBase::update), once per position step,
        after land detection and before the mode's setpoint is computed: the conditions
        ``flags`` (bridge.safety) and the parameters give an action; its nav state flies while
        it lasts, the user's mode again when it clears. Disarm disarms; Terminate stops the
        motors for good (``motors_on``)."""
        params = self._fs_params.get()
        state = failsafe.VehicleState(self.armed, NAV_OF_MODE[self.user_mode])
        self.fs_memory, d = failsafe.update(self.fs_memory, t, state, flags, params,
                                            self._mode_set)
        self._mode_set = False
        lost = flags.offboard_lost and self.armed and self.user_mode is FlightMode.OFFBOARD
        if lost and not self._offboard_lost:
            self.stats["offboard_loss"] += 1
        self._offboard_lost = lost
        for notice in d.notices:
            self.out.statustext(notice.severity, notice.text)
        if d.action is not self.fs_action:
            self.stats[f"failsafe_{d.action.name.lower()}"] += 1
        self.fs_action = d.action
        self.in_failsafe = d.in_failsafe
        if d.action is Action.DISARM and self.armed:
            self.force_disarm("Disarmed by failsafe")
            return
        if d.action is Action.TERMINATE and self.mode is not FlightMode.TERMINATION:
            self.out.statustext(mav.MAV_SEVERITY_CRITICAL, "Flight termination active")
        mode = MODE_OF_NAV.get(d.nav_state, self.user_mode)
        if mode is not self.mode:
            self._fly(mode)

    @property
    def motors_on(self) -> bool:
        """Armed and not terminated (PX4 actuator_armed.force_failsafe stops the outputs)."""
        return self.armed and self.fs_action is not Action.TERMINATE
