"""GCS-style trajectory commander (``flightcore fly``) and the one-command demo.

Modules: ``urls`` (connection URLs), ``shapes`` (square, time warp, chaining), ``wpfile``
(waypoint files), ``plan`` (what to fly, anchored at the takeoff point), ``px4`` (modes and
MAVLink constants), ``link`` (pymavlink connection, telemetry, commands, tlog), ``tracking``
(error statistics), ``commander`` (the flight sequence), ``mission`` (AUTO.MISSION path),
``report`` (summary), ``demo``.
"""
