"""Errors a user can act on; the CLI prints them as one line and exits non-zero."""


class FlightcoreError(Exception):
    """Base of every error that is the user's input, not our bug (printed as one line)."""


class ConfigError(FlightcoreError, ValueError):
    """A configuration file or value is missing, malformed or out of range."""
