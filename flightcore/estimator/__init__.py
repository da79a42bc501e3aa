"""State estimation: IMU strapdown + error-state Kalman filter with a delayed fusion horizon.

    nav.strapdown(nav, imu, dt, g)                 -> NavState        (1 kHz, plain floats)
    ekf.predict_covariance(P, nav, f, dt, noise)   -> P               (filter rate, numpy 15x15)
    ekf.fuse(nav, P, y, H, r, gate)                -> FusionResult    (scalar sequential updates)
    Estimator (shell): buffers, delayed horizon, output predictor, status  (like cascade.Cascade)

No I/O; the measurements come in as the typed samples of ``measurements``.
"""

from flightcore.estimator.filter import Estimator, EstimatorStatus
from flightcore.estimator.measurements import BaroSample, GpsFix, ImuSample, MagSample, MocapPose
from flightcore.estimator.nav import NavState
from flightcore.estimator.params import EstimatorParams

__all__ = ["BaroSample", "Estimator", "EstimatorParams", "EstimatorStatus", "GpsFix",
           "ImuSample", "MagSample", "MocapPose", "NavState"]
