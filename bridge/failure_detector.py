"""PX4's attitude failure detector (commander/failure_detector/FailureDetector.cpp), pure.

    roll, pitch [rad] + FD_FAIL_R/FD_FAIL_P [deg] + FD_FAIL_R_TTRI/FD_FAIL_P_TTRI [s]
      -> one hysteresis per axis (``FailureDetector::updateAttitudeStatus``)
      -> FailureStatus(roll, pitch): ``fd_critical_failure`` for the failsafe

Only evaluated while attitude control runs (``flag_control_attitude_enabled``); otherwise the
flags reset, as PX4 does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from bridge import hysteresis
from bridge.hysteresis import Hyst


@dataclass(frozen=True, slots=True)
class FailureDetectorParams:
    """PX4 failure_detector_params.c names and defaults."""

    fd_fail_r_deg: float = 60.0        # FD_FAIL_R: max roll [deg], 0 disables
    fd_fail_p_deg: float = 60.0        # FD_FAIL_P: max pitch [deg], 0 disables
    fd_fail_r_ttri_s: float = 0.3      # FD_FAIL_R_TTRI: roll beyond the limit this long [s]
    fd_fail_p_ttri_s: float = 0.3      # FD_FAIL_P_TTRI


PARAM_NAMES = {"FD_FAIL_R": "fd_fail_r_deg", "FD_FAIL_P": "fd_fail_p_deg",
               "FD_FAIL_R_TTRI": "fd_fail_r_ttri_s", "FD_FAIL_P_TTRI": "fd_fail_p_ttri_s"}


class FailureStatus(NamedTuple):
    """The detector's memory and output (PX4 ``failure_detector_status``)."""

    roll_h: Hyst = hysteresis.initial(False)
    pitch_h: Hyst = hysteresis.initial(False)

    @property
    def roll(self) -> bool:
        return self.roll_h.state

    @property
    def pitch(self) -> bool:
        return self.pitch_h.state

    @property
    def attitude_failure(self) -> bool:
        return self.roll or self.pitch


def update_attitude(status: FailureStatus, roll_rad: float, pitch_rad: float, t_s: float,
                    params: FailureDetectorParams, attitude_control: bool = True
                    ) -> FailureStatus:
    """``FailureDetector::updateAttitudeStatus`` (Euler roll/pitch of the attitude, ZYX)."""
    if not attitude_control:
        return FailureStatus()
    max_roll = abs(math.radians(params.fd_fail_r_deg))
    max_pitch = abs(math.radians(params.fd_fail_p_deg))
    roll_bad = max_roll > 0.0 and not abs(roll_rad) <= max_roll       # NaN counts as failed
    pitch_bad = max_pitch > 0.0 and not abs(pitch_rad) <= max_pitch
    return FailureStatus(
        hysteresis.step(status.roll_h, roll_bad, t_s, 0.0, params.fd_fail_r_ttri_s),
        hysteresis.step(status.pitch_h, pitch_bad, t_s, 0.0, params.fd_fail_p_ttri_s))
