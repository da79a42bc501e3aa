"""What ``flightcore sweep`` writes: Parquet results, worst-case scenario files, PNG plots."""

from __future__ import annotations

import math
import shlex
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from flightcore.errors import FlightcoreError
from sitl.scenario import scenario_to_toml
from sitl.sweep.aggregate import ControllerSummary, Distribution
from sitl.sweep.chunks import FlightResult
from sitl.sweep.spec import SweepSpec


def write_parquet(columns: dict[str, list], path: Path) -> Path:
    """The results table (one row per flight and controller) as Parquet."""
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        raise FlightcoreError("the sweep's Parquet results need pyarrow "
                              "(pip install 'flightcore[sweep]')") from None
    pq.write_table(pa.table(columns), path)
    return path


def write_worst(spec: SweepSpec, summaries: Sequence[ControllerSummary], folder: Path,
                engine: str = "fast") -> list[tuple[FlightResult, Path, str]]:
    """Each worst flight as a scenario TOML and the ``flightcore sim`` command replaying it."""
    folder.mkdir(parents=True, exist_ok=True)
    for stale in folder.glob("*.toml"):          # a previous sweep's worst cases
        stale.unlink()
    out = []
    for s in summaries:
        for rank, r in enumerate(s.worst, 1):
            path = folder / f"{s.controller}-{rank}-flight{r.index}.toml"
            head = (f"# Sweep {spec.name} ({spec.source}), flight {r.index}, seed {r.seed}, "
                    f"base scenario {r.base}.\n# With controller {s.controller}: exit "
                    f"{r.metrics.exit_status}, rmse {r.metrics.rmse_m:.6g} m, max error "
                    f"{r.metrics.max_error_m:.6g} m.\n")
            path.write_text(head + scenario_to_toml(r.scenario))
            out.append((r, path, replay_command(path, s.controller, engine)))
    return out


def replay_command(path: Path, controller: str, engine: str = "fast") -> str:
    """The one command that flies a written worst case again, exactly (on the same engine)."""
    cmd = f"flightcore sim {shlex.quote(str(path))} --controller {shlex.quote(controller)}"
    return cmd if engine == "fast" else f"{cmd} --engine {engine}"


def summary_json(spec: SweepSpec, summaries: Sequence[ControllerSummary],
                 worst: Sequence[tuple[FlightResult, Path, str]], extra: dict[str, Any]
                 ) -> dict[str, Any]:
    commands = {(r.controller, r.index): (str(p), cmd) for r, p, cmd in worst}
    return {
        "spec": spec.name, "source": spec.source, "vehicles": spec.vehicles,
        "seed": spec.seed, "controllers": [{
            "controller": s.controller, "flights": s.flights,
            "exit_status": dict(s.exit_status), "failure_rate": s.failure_rate,
            "rmse_m": _dist(s.rmse_m), "max_error_m": _dist(s.max_error_m),
            **({"recovery": s.recovery.to_json()} if s.recovery is not None else {}),
            "worst": [{
                "flight": r.index, "seed": r.seed, "scenario": r.base,
                "exit_status": r.metrics.exit_status, "rmse_m": _num(r.metrics.rmse_m),
                "max_error_m": _num(r.metrics.max_error_m),
                "file": commands[(s.controller, r.index)][0],
                "command": commands[(s.controller, r.index)][1]} for r in s.worst],
        } for s in summaries],
        **extra,
    }


def format_report(spec: SweepSpec, summaries: Sequence[ControllerSummary],
                  worst: Sequence[tuple[FlightResult, Path, str]]) -> str:
    lines = [f"sweep {spec.name}: {spec.vehicles} flights x {len(summaries)} controller(s), "
             f"seed {spec.seed}" + (f" -- {spec.description}" if spec.description else "")]
    head = (f"{'controller':<10} {'metric':<12} {'n':>6} {'p50[mm]':>10} {'p95[mm]':>10} "
            f"{'p99[mm]':>10} {'max[mm]':>10}")
    for s in summaries:
        status = ", ".join(f"{k} {v}" for k, v in s.exit_status)
        lines += ["", f"{s.controller}: failure rate {s.failure_rate * 100:.1f} % ({status})",
                  "  (distributions over the flights that ran to their end)", head]
        for name, d in (("rmse", s.rmse_m), ("max error", s.max_error_m)):
            lines.append(f"{s.controller:<10} {name:<12} {d.n:>6} {d.p50 * 1e3:>10.2f} "
                         f"{d.p95 * 1e3:>10.2f} {d.p99 * 1e3:>10.2f} {d.max * 1e3:>10.2f}")
        if s.recovery is not None:
            from sitl.sweep.recovery_hook import format_summary
            lines += format_summary(s.recovery, s.controller)
    if worst:
        lines += ["", "worst cases (each command replays the flight exactly):"]
        for r, _, cmd in worst:
            lines.append(f"  {r.controller:<8} flight {r.index:<6} seed {r.seed:<20} "
                         f"{r.metrics.exit_status:<12} max {r.metrics.max_error_m * 1e3:9.2f} mm"
                         f"  {cmd}")
    return "\n".join(lines)


def plot(columns: dict[str, list], varied: Sequence[str], out: Path) -> list[Path]:
    """Histograms of RMSE and max error per controller, exit statuses, error vs parameters."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    ctrl = np.array(columns["controller"])
    status = np.array(columns["exit_status"])
    names = list(dict.fromkeys(columns["controller"]))
    paths = []
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for ax, key, label in ((axes[0], "rmse_m", "RMSE"), (axes[1], "max_error_m", "max error")):
        mm = np.array(columns[key], dtype=float) * 1e3
        usable = (status == "ok") & np.isfinite(mm) & (mm > 0)
        if not usable.any():
            continue
        # one set of log bins for all controllers, so their histograms compare
        bins = np.geomspace(mm[usable].min() / 1.1, mm[usable].max() * 1.1, 50)
        for c in names:
            v = mm[usable & (ctrl == c)]
            if v.size:
                ax.hist(v, bins=bins, alpha=0.6, label=c)
        ax.set_xscale("log")
        ax.set_xlabel(f"{label} [mm] (flights that ran to their end)")
        ax.set_ylabel("flights")
        ax.legend()
    paths.append(_save(fig, out / "errors.png", plt))

    fig, ax = plt.subplots(figsize=(6, 4))
    kinds = sorted(set(status))
    width = 0.8 / max(1, len(names))
    for i, c in enumerate(names):
        counts = [int(np.sum((ctrl == c) & (status == k))) for k in kinds]
        ax.bar(np.arange(len(kinds)) + i * width, counts, width, label=c)
    ax.set_xticks(np.arange(len(kinds)) + width * (len(names) - 1) / 2, kinds)
    ax.set_ylabel("flights")
    ax.legend()
    paths.append(_save(fig, out / "exit_status.png", plt))

    if varied:
        cols = min(3, len(varied))
        rows = math.ceil(len(varied) / cols)
        fig, axs = plt.subplots(rows, cols, figsize=(4 * cols, 3.2 * rows), squeeze=False)
        err = np.array(columns["max_error_m"], dtype=float)
        for ax, key in zip(axs.flat, varied, strict=False):
            x = np.array(columns[key], dtype=float)
            for c in names:
                sel = ctrl == c
                ax.scatter(x[sel], err[sel] * 1e3, s=6, label=c)
            ax.set_yscale("log")
            ax.set_xlabel(key)
            ax.set_ylabel("max error [mm]")
        for ax in list(axs.flat)[len(varied):]:
            ax.set_visible(False)
        axs.flat[0].legend()
        paths.append(_save(fig, out / "error_vs_parameters.png", plt))
    return paths


def _save(fig: Any, path: Path, plt: Any) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _dist(d: Distribution) -> dict[str, float | int | None]:
    return {"n": d.n, "p50": _num(d.p50), "p95": _num(d.p95), "p99": _num(d.p99),
            "max": _num(d.max)}


def _num(v: float) -> float | None:
    return v if math.isfinite(v) else None
