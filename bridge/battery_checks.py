"""PX4's battery warning levels (lib/battery, BatteryChecks), pure.

    state of charge + BAT_LOW_THR/BAT_CRIT_THR/BAT_EMERGEN_THR -> BatteryWarning (latched while
    armed) -> ``FailsafeFlags.battery_warning``
"""

from __future__ import annotations

from dataclasses import dataclass

from bridge.failsafe import BatteryWarning


@dataclass(frozen=True, slots=True)
class BatteryThresholds:
    """PX4 BAT_LOW_THR, BAT_CRIT_THR, BAT_EMERGEN_THR (lib/battery, defaults)."""

    low: float = 0.15
    critical: float = 0.07
    emergency: float = 0.05


def battery_warning(remaining: float, thr: BatteryThresholds) -> BatteryWarning:
    """``Battery::determineWarning``: the warning of a state of charge in [0, 1]."""
    if not remaining >= thr.emergency:                  # NaN counts as empty
        return BatteryWarning.EMERGENCY
    if remaining < thr.critical:
        return BatteryWarning.CRITICAL
    if remaining < thr.low:
        return BatteryWarning.LOW
    return BatteryWarning.NONE


def latch_battery_warning(previous: BatteryWarning, now: BatteryWarning, armed: bool
                          ) -> BatteryWarning:
    """``BatteryChecks::checkAndReport``: while armed the warning only gets worse."""
    return max(previous, now) if armed else now
