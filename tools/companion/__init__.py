"""``flightcore companion``: the fly commander's flight sequence with flightcore's position loop
running here in front of the autopilot (``bridge.companion``) instead of the vehicle's own.

Modules: ``streamer`` (the position loop at a fixed rate, SET_ATTITUDE_TARGET), ``flight`` (the
commander: estimate streams, hover thrust, OFFBOARD, safety stops, routing while it lingers).
"""
