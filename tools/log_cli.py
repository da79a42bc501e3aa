"""``flightcore log summary|report|export|params``: telemetry log analysis commands."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

PROGRESS_MIN_BYTES = 8 * 1024 * 1024   # show a progress bar for files at least this big


def _load(args: argparse.Namespace, path: Path | None = None,
          types: list[str] | None = None) -> Any:
    """Read a tlog with a progress bar on large files; print damage warnings on stderr."""
    from tools.logs.progress import ProgressBar
    from tools.logs.reader import read_tlog

    path = Path(args.file) if path is None else path
    show = args.progress == "always" or (
        args.progress == "auto" and sys.stderr.isatty() and path.is_file()
        and path.stat().st_size >= PROGRESS_MIN_BYTES)
    bar = ProgressBar(f"reading {path.name}") if show else None
    try:
        log = read_tlog(path, dialect=args.dialect, types=types, progress=bar)
    finally:
        if bar is not None:
            bar.close()
    for note in log.warnings:
        print(f"flightcore: warning: {note}", file=sys.stderr)
    return log


def _summary(args: argparse.Namespace) -> int:
    from tools.logs.summary import render_text, summarize

    s = summarize(_load(args))
    print(json.dumps(s.to_json(), indent=2) if args.json else render_text(s))
    return 0


def _report(args: argparse.Namespace) -> int:
    from tools.logs.report import write_report

    out = Path(args.out) if args.out else Path("out") / f"{Path(args.file).stem}_report"
    result = write_report(_load(args), out)
    print(f"report: {result.html}")
    for line in result.text_lines():
        print(line)
    return 0


def _export(args: argparse.Namespace) -> int:
    from tools.logs.export import ExportFormat, export

    fmt = ExportFormat(args.format)
    out = Path(args.out) if args.out else Path("out") / f"{Path(args.file).stem}_{fmt.value}"
    log = _load(args, types=args.types if fmt is ExportFormat.PARQUET else None)
    result = export(log, fmt, out, args.types, args.rate)
    for note in result.notes:
        print(f"flightcore: note: {note}", file=sys.stderr)
    for path, rows in zip(result.files, result.rows, strict=True):
        print(f"{path}  ({rows} rows)")
    return 0


def _params(args: argparse.Namespace) -> int:
    from tools.logs.params import diff, parameters, render_diff, render_params

    params = parameters(_load(args), args.sysid)
    if args.diff is None:
        if args.json:
            print(json.dumps({p.name: p.value for p in params.values()}, indent=2))
        else:
            print(render_params(params))
        return 0
    other = parameters(_load(args, Path(args.diff)), args.sysid)
    diffs = diff(params, other)
    if args.json:
        print(json.dumps([{"name": d.name, "change": d.change.value, "old": d.old,
                           "new": d.new} for d in diffs], indent=2))
    else:
        print(render_diff(diffs))
    return 0


def register(subparsers: Any) -> None:
    """Add ``log`` and its sub-commands to the ``flightcore`` parser."""
    log = subparsers.add_parser(
        "log", help="analyse MAVLink telemetry logs (.tlog)",
        description="Analyse MAVLink telemetry logs (.tlog of flightcore, PX4, ArduPilot, "
                    "MAVProxy, QGroundControl).")
    sub = log.add_subparsers(dest="log_command", metavar="SUBCOMMAND", required=True)

    def common(p: argparse.ArgumentParser) -> None:
        p.add_argument("file", metavar="FILE", help="telemetry log (.tlog)")
        p.add_argument("--dialect", default="ardupilotmega",
                       help="pymavlink MAVLink 2 dialect for message definitions "
                            "(default: ardupilotmega, as mavutil)")
        p.add_argument("--progress", choices=("auto", "always", "never"), default="auto",
                       help="progress bar on stderr (auto: large files on a terminal)")

    p = sub.add_parser("summary", help="duration, sources, counts and rates, loss, modes, "
                                       "arming, status text")
    common(p)
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=_summary)

    p = sub.add_parser("report", help="tracking error and an HTML report with plots")
    common(p)
    p.add_argument("--out", metavar="DIR", help="output directory (default out/<log>_report)")
    p.set_defaults(func=_report)

    p = sub.add_parser("export", help="Parquet tables per message type, or a dense CSV")
    common(p)
    p.add_argument("--format", choices=("parquet", "csv"), required=True)
    p.add_argument("--types", nargs="+", metavar="TYPE",
                   help="message types (all for Parquet; required for CSV)")
    p.add_argument("--rate", type=float, metavar="HZ",
                   help="CSV time base at a fixed rate (default: every message time)")
    p.add_argument("--out", metavar="DIR", help="output directory (default out/<log>_<format>)")
    p.set_defaults(func=_export)

    p = sub.add_parser("params", help="parameter dump, or diff against another log")
    common(p)
    p.add_argument("--diff", metavar="OTHER", help="second log to compare with")
    p.add_argument("--sysid", type=int, help="system id (default: the one sending most "
                                             "PARAM_VALUE)")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=_params)
