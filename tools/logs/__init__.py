"""Telemetry log (tlog) analysis: a columnar reader exact to pymavlink, summaries, tracking-error
reports, Parquet/CSV export and parameter dumps."""

from __future__ import annotations

from tools.logs.errors import TlogError
from tools.logs.reader import Status, Tlog, read_tlog
from tools.logs.table import MessageTable

__all__ = ["MessageTable", "Status", "Tlog", "TlogError", "read_tlog"]
