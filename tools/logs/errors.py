"""Errors of the log tools that the user can act on (printed by the CLI as one line)."""

from __future__ import annotations

from flightcore.errors import FlightcoreError


class TlogError(FlightcoreError):
    """A telemetry log is missing, empty, not a tlog, or cannot be analysed as asked."""
