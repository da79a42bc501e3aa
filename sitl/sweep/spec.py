"""Sweep specs: a TOML file naming base scenarios, controllers and the spreads to sample.

::

    [sweep]
    description = "..."
    scenarios = ["paper-nominal"]      # shipped names or paths (relative to the spec file);
                                       # each flight picks one, equally likely
    controllers = ["default", "paper"] # every sampled flight is flown by each
    vehicles = 1000                    # sampled flights (per controller)
    seed = 1
    worst = 5                          # worst cases kept per controller
    chunk_size = 10                    # flights per task (fixed: results never depend on it)
    flight = "run"                     # run (sitl.batch) | recovery (rotor-loss recovery and
                                       # the nominal cascade beside it: recovery_hook)

    [vary.uncertainty]                 # plant-only factors (replace the base scenario's)
    mass = { uniform = [0.9, 1.1] }
    inertia = { same_as = "mass" }     # the same draw as mass (the paper scales both)
    thrust_coeff = { normal = [1.0, 0.03], clip = [0.9, 1.1] }

    [vary.wind]                        # replaces the base scenario's wind
    speed_m_s = { uniform = [0.0, 5.0] }
    heading_deg = { uniform = [0.0, 360.0] }   # where the air goes, clockwise from north
    down_m_s = 0.0
    turbulence = { choice = ["none", "light", "moderate"] }

    [[vary.disturbance]]               # each is added to the base's, with this probability
    probability = 1.0
    kind = "force"                     # force (NED, N) | torque (FRD, N m)
    axis = { choice = ["x", "y", "z"] }
    shape = "pulse"                    # pulse | step | ramp
    start_s = { uniform = [10.0, 40.0] }
    duration_s = 0.05
    magnitude = { uniform = [-10.0, 10.0] }

    [vary.rotor_failure]               # replaces the base scenario's failures
    probability = 1.0
    rotor = { choice = [1, 2, 3, 4] }
    t_s = { uniform = [3.0, 6.0] }

See ``sitl.sweep.dists`` for the distribution forms. Every error names the file and the key.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from flightcore.errors import ConfigError
from flightcore.params import read_toml
from sitl.disturbances import AXES, Kind, Shape, Turbulence
from sitl.scenario import Scenario, load_scenario
from sitl.sweep.dists import (
    NON_NEGATIVE,
    POSITIVE,
    PROBABILITY,
    REAL,
    Dist,
    Domain,
    options,
    outcomes,
    outcomes_low,
    parse_dist,
)

UNCERTAINTY_KEYS = ("mass", "inertia", "thrust_coeff", "drag_coeff")
_SWEEP_KEYS = {"description", "scenarios", "controllers", "vehicles", "seed", "worst",
               "chunk_size", "flight"}
FLIGHT_HOOKS = ("run", "recovery")      # sitl.batch (default) | sitl.sweep.recovery_hook
_WIND = {"speed_m_s": NON_NEGATIVE, "heading_deg": REAL, "down_m_s": REAL,
         "turbulence": options(*(t.value for t in Turbulence))}
_DISTURBANCE = {"kind": options(*(k.value for k in Kind)), "axis": options(*AXES),
                "shape": options(*(s.value for s in Shape)), "start_s": NON_NEGATIVE,
                "duration_s": NON_NEGATIVE, "magnitude": REAL}
_ROTOR_FAILURE = {"rotor": options(1, 2, 3, 4), "t_s": NON_NEGATIVE}


@dataclass(frozen=True, slots=True)
class SameAs:
    """An uncertainty factor equal to another factor's draw."""

    key: str


@dataclass(frozen=True, slots=True)
class Occurrence:
    """A sampled table (a disturbance or a rotor failure) and how likely it is per flight."""

    probability: float
    fields: tuple[tuple[str, Dist], ...]      # in the table's fixed key order


@dataclass(frozen=True, slots=True)
class WindSpec:
    speed_m_s: Dist | None                     # None keeps the base scenario's mean wind
    heading_deg: Dist | None
    down_m_s: Dist | None
    turbulence: Dist | None                    # None keeps the base scenario's level


@dataclass(frozen=True, slots=True)
class SweepSpec:
    """One Monte-Carlo campaign, as parsed from its TOML file."""

    name: str
    description: str
    source: str                                # the file (or shipped name) it came from
    scenarios: tuple[Scenario, ...]
    controllers: tuple[str, ...]
    vehicles: int
    seed: int
    worst: int
    chunk_size: int
    uncertainty: tuple[tuple[str, Dist | SameAs], ...]
    wind: WindSpec | None
    disturbances: tuple[Occurrence, ...]
    rotor_failure: Occurrence | None
    flight: str = "run"                        # FLIGHT_HOOKS: what flies each sampled flight


def shipped_specs() -> list[str]:
    """Names of the sweep specs shipped in the package."""
    folder = resources.files("sitl.sweep").joinpath("specs")
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml"))


def load_spec(name_or_path: str) -> SweepSpec:
    """Load a shipped spec by name, or a spec file by path."""
    path = Path(name_or_path)
    if name_or_path.endswith(".toml") or path.exists():
        data = read_toml(path)
        return parse_spec(path.stem, data, source=str(path), folder=path.parent)
    res = resources.files("sitl.sweep").joinpath(f"specs/{name_or_path}.toml")
    if not res.is_file():
        raise ConfigError(f"unknown sweep spec {name_or_path!r} "
                          f"(have: {', '.join(shipped_specs())}, or a path to a .toml file)")
    with resources.as_file(res) as p:
        return parse_spec(name_or_path, tomllib.loads(res.read_text()), source=name_or_path,
                          folder=p.parent)


def parse_spec(name: str, data: dict[str, Any], *, source: str, folder: Path) -> SweepSpec:
    """Build a SweepSpec from parsed TOML; base scenario paths are relative to ``folder``."""
    where = f"{source}:"
    _no_unknown(f"{where} top level", data, {"sweep", "vary"})
    sw = data.get("sweep")
    if not isinstance(sw, dict):
        raise ConfigError(f"{where} missing [sweep] table")
    _no_unknown(f"{where} [sweep]", sw, _SWEEP_KEYS)
    names = _str_list(sw.get("scenarios"), f"{where} [sweep] scenarios")
    controllers = _str_list(sw.get("controllers", ["default"]), f"{where} [sweep] controllers")
    flight = sw.get("flight", "run")
    if flight not in FLIGHT_HOOKS:
        raise ConfigError(f"{where} [sweep] flight must be one of {', '.join(FLIGHT_HOOKS)}, "
                          f"got {flight!r}")
    if len(set(controllers)) != len(controllers):
        raise ConfigError(f"{where} [sweep] controllers: listed twice")
    vary = data.get("vary", {})
    _no_unknown(f"{where} [vary]", vary, {"uncertainty", "wind", "disturbance",
                                          "rotor_failure"})
    dists = vary.get("disturbance", [])
    if not isinstance(dists, list):
        raise ConfigError(f"{where} [[vary.disturbance]] must be an array of tables")
    return SweepSpec(
        name=name, description=str(sw.get("description", "")), source=source,
        scenarios=tuple(_base(n, folder, f"{where} [sweep] scenarios") for n in names),
        controllers=tuple(controllers),
        vehicles=_int(sw, "vehicles", where, 1, 100),
        seed=_int(sw, "seed", where, 0, 0, maximum=2**32 - 1),
        worst=_int(sw, "worst", where, 0, 5),
        chunk_size=_int(sw, "chunk_size", where, 1, 10),
        uncertainty=_uncertainty(vary.get("uncertainty", {}), f"{where} [vary.uncertainty]"),
        wind=_wind(vary["wind"], f"{where} [vary.wind]") if "wind" in vary else None,
        disturbances=tuple(_disturbance(d, f"{where} [[vary.disturbance]] #{i + 1}")
                           for i, d in enumerate(dists)),
        rotor_failure=_occurrence(vary["rotor_failure"], f"{where} [vary.rotor_failure]",
                                  _ROTOR_FAILURE, {}) if "rotor_failure" in vary else None,
        flight=flight,
    )


def _base(name: str, folder: Path, where: str) -> Scenario:
    relative = folder / name
    try:
        return load_scenario(str(relative) if name.endswith(".toml") else name)
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None


def _uncertainty(table: Any, where: str) -> tuple[tuple[str, Dist | SameAs], ...]:
    _no_unknown(where, table, set(UNCERTAINTY_KEYS))
    out: list[tuple[str, Dist | SameAs]] = []
    for key in UNCERTAINTY_KEYS:
        if key not in table:
            continue
        raw = table[key]
        if isinstance(raw, dict) and set(raw) == {"same_as"}:
            ref = raw["same_as"]
            chained = isinstance(table.get(ref), dict) and "same_as" in table[ref]
            if ref not in table or ref == key or chained:
                raise ConfigError(f"{where} {key}: same_as must name another sampled factor "
                                  f"that is not itself same_as, got {ref!r}")
            out.append((key, SameAs(ref)))
        else:
            out.append((key, parse_dist(raw, f"{where} {key}", POSITIVE)))
    return tuple(out)


def _wind(table: Any, where: str) -> WindSpec:
    _no_unknown(where, table, set(_WIND))
    got = {k: parse_dist(table[k], f"{where} {k}", dom) for k, dom in _WIND.items()
           if k in table}
    if "speed_m_s" not in got and ({"heading_deg", "down_m_s"} & set(got)):
        raise ConfigError(f"{where}: heading_deg and down_m_s need speed_m_s")
    return WindSpec(got.get("speed_m_s"), got.get("heading_deg"), got.get("down_m_s"),
                    got.get("turbulence"))


def _disturbance(table: Any, where: str) -> Occurrence:
    occ = _occurrence(table, where, _DISTURBANCE, {"duration_s": 0.0, "kind": "force"})
    f = dict(occ.fields)
    if "pulse" in outcomes(f["shape"]) and outcomes_low(f["duration_s"]) <= 0.0:
        raise ConfigError(f"{where}: a pulse needs duration_s > 0 in every draw")
    return occ


def _occurrence(table: Any, where: str, domains: dict[str, Domain],
                defaults: dict[str, Any]) -> Occurrence:
    _no_unknown(where, table, set(domains) | {"probability"})
    prob = table.get("probability", 1.0)
    if not PROBABILITY.contains(prob):
        raise ConfigError(f"{where} probability must be {PROBABILITY.what}, got {prob!r}")
    fields = []
    for key, dom in domains.items():
        if key not in table and key not in defaults:
            raise ConfigError(f"{where}: missing key {key}")
        fields.append((key, parse_dist(table.get(key, defaults.get(key)), f"{where} {key}",
                                       dom)))
    return Occurrence(float(prob), tuple(fields))


def _no_unknown(where: str, table: Any, allowed: set[str]) -> None:
    if not isinstance(table, dict):
        raise ConfigError(f"{where} must be a table")
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise ConfigError(f"{where}: unknown key(s): {', '.join(unknown)} "
                          f"(allowed: {', '.join(sorted(allowed))})")


def _str_list(v: Any, where: str) -> list[str]:
    if isinstance(v, str):
        v = [v]
    if not isinstance(v, list) or not v or not all(isinstance(s, str) and s for s in v):
        raise ConfigError(f"{where} must be a non-empty list of names, got {v!r}")
    return v


def _int(table: dict[str, Any], key: str, where: str, minimum: int, default: int, *,
         maximum: int | None = None) -> int:
    v = table.get(key, default)
    if (isinstance(v, bool) or not isinstance(v, int) or v < minimum
            or (maximum is not None and v > maximum)):
        limit = f"in [{minimum}, {maximum}]" if maximum is not None else f">= {minimum}"
        raise ConfigError(f"{where} [sweep] {key} must be an integer {limit}, got {v!r}")
    return v
