"""Companion mode: flightcore's position loop in front of a remote PX4-like autopilot.

    autopilot link -> estimate.intake (ODOMETRY | LOCAL_POSITION_NED + ATTITUDE_QUATERNION,
                      HIGHRES_IMU) -> estimate.predict (to when the setpoint applies)
    setpoint + estimate -> pilot.Pilot (flightcore position stage) -> SET_ATTITUDE_TARGET
                      (quaternion, normalised thrust via thrust.ThrustScale, body-rate ff)
    GCS link <-> router.Router <-> autopilot link (ids kept, no loops); safety.check stops us

Modules: ``estimate`` (intake, prediction), ``thrust`` (hover thrust, normalisation),
``pilot`` (the cascade's position stage on the estimate), ``router`` (routing decisions),
``safety`` (when to stop streaming), ``relay`` (the GCS link: forwarding, our HEARTBEAT and
STATUSTEXT as MAV_COMP_ID_ONBOARD_COMPUTER). No module here opens the autopilot link: the
caller passes it in (``tools/companion``).
"""
