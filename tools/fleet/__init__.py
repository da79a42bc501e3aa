"""Fleets: many vehicles at once (supervised SITL group, MQTT monitor, fleet flights)."""
