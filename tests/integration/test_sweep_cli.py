"""`flightcore sweep` as a user runs it: in-process, on a LocalCluster, on a real scheduler;
bit-identical results everywhere, worst cases replayed exactly by `flightcore sim`, and a worker
killed mid-sweep losing no flight."""

from __future__ import annotations

import json
import shlex
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.integration.dask_harness import loopback_cluster
from tests.unit.test_sweep_run import deterministic

SHORT = """[scenario]
description = "short hover"
duration_s = 3.0
trajectory = "hover"
metrics_from_s = 1.0
initial_pos_ned_m = [0.0, 0.0, -2.0]
"""
SPEC = """[sweep]
scenarios = ["short.toml"]
controllers = ["default", "paper"]
vehicles = 6
seed = 21
worst = 2
chunk_size = 2

[vary.uncertainty]
mass = { uniform = [0.9, 1.1] }
inertia = { same_as = "mass" }

[vary.wind]
speed_m_s = { uniform = [0.0, 4.0] }
heading_deg = { uniform = [0.0, 360.0] }
turbulence = { choice = ["none", "light", "moderate"] }

[[vary.disturbance]]
axis = { choice = ["x", "y", "z"] }
shape = "pulse"
start_s = { uniform = [1.2, 2.0] }
duration_s = { uniform = [0.02, 0.08] }
magnitude = { uniform = [-10.0, 10.0] }

[vary.rotor_failure]
probability = 0.3
rotor = { choice = [1, 2, 3, 4] }
t_s = { uniform = [2.0, 2.8] }
"""


def _flightcore(*args: str, timeout: float = 600) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "tools.cli", *args], capture_output=True,
                          text=True, timeout=timeout, stdin=subprocess.DEVNULL)


def _write_spec(tmp_path: Path, spec: str = SPEC) -> Path:
    (tmp_path / "short.toml").write_text(SHORT)
    path = tmp_path / "tiny.toml"
    path.write_text(spec)
    return path


def _sweep(spec: Path, out: Path, *extra: str) -> dict:
    res = _flightcore("sweep", str(spec), "--out", str(out), "--json", *extra)
    assert res.returncode == 0, res.stderr[-3000:]
    return json.loads(res.stdout)


def test_sweep_local_files_and_exact_replay(tmp_path: Path) -> None:
    import pyarrow.parquet as pq

    spec = _write_spec(tmp_path)
    out = tmp_path / "local"
    res = _flightcore("sweep", str(spec), "--out", str(out), "--workers", "0")
    assert res.returncode == 0, res.stderr[-3000:]
    assert "p95[mm]" in res.stdout and "flightcore sim" in res.stdout
    assert "12/12 flights" in res.stderr                    # the progress bar
    summary = json.loads((out / "summary.json").read_text())
    assert [c["controller"] for c in summary["controllers"]] == ["default", "paper"]
    for c in summary["controllers"]:
        assert c["flights"] == 6 and sum(c["exit_status"].values()) == 6
        assert len(c["worst"]) == 2
    table = pq.read_table(out / "results.parquet").to_pylist()
    assert len(table) == 12
    assert {p.name for p in out.iterdir()} >= {"errors.png", "exit_status.png",
                                                "error_vs_parameters.png", "worst"}
    # every worst case: its printed command replays the flight bit for bit
    for c in summary["controllers"]:
        for w in c["worst"]:
            argv = shlex.split(w["command"])
            assert argv[0] == "flightcore" and argv[1] == "sim"
            replay = _flightcore(*argv[1:], "--json")
            assert replay.returncode in (0, 1), replay.stderr
            got = json.loads(replay.stdout)
            row = next(r for r in table
                       if r["flight"] == w["flight"] and r["controller"] == c["controller"])
            for key in ("rmse_m", "max_error_m", "rmse_all_m", "max_tilt_deg", "saturation_s",
                        "sim_time_s", "exit_status"):
                assert got[key] == row[key] or (got[key] is None and row[key] != row[key]), key


def test_bad_input_is_one_line(tmp_path: Path) -> None:
    spec = _write_spec(tmp_path, SPEC.replace("vehicles = 6", "vehicles = 'six'"))
    res = _flightcore("sweep", str(spec), "--workers", "0")
    assert res.returncode == 2 and "tiny.toml" in res.stderr and "vehicles" in res.stderr
    res = _flightcore("sweep", "no-such-spec", "--workers", "0")
    assert res.returncode == 2 and "paper-pm10" in res.stderr
    res = _flightcore("sweep", str(_write_spec(tmp_path)), "--workers", "-1")
    assert res.returncode == 2 and "--workers" in res.stderr
    res = _flightcore("sweep", str(_write_spec(tmp_path)), "--worker-wait", "0")
    assert res.returncode == 2 and "--worker-wait" in res.stderr
    res = _flightcore("sweep", str(spec.with_name("tiny.toml")), "--scheduler",
                      "tcp://127.0.0.1:9", "--workers", "0", timeout=180)
    assert res.returncode == 2 and "cannot reach the Dask scheduler" in res.stderr


def test_same_seed_same_bits_locally_on_localcluster_and_on_a_scheduler(tmp_path: Path) -> None:
    spec = _write_spec(tmp_path)
    local = _sweep(spec, tmp_path / "a", "--workers", "0")
    _sweep(spec, tmp_path / "b", "--workers", "2")
    with loopback_cluster(2, tmp_path / "dask") as cluster:
        remote = _sweep(spec, tmp_path / "c", "--scheduler", cluster.address)
    assert remote["scheduler"] == cluster.address and local["workers"] == 0
    a, b, c = ((tmp_path / d / "results.parquet").read_bytes() for d in "abc")
    assert a == b == c
    assert _without_paths(local) == _without_paths(remote)
    other = _sweep(spec, tmp_path / "d", "--workers", "0", "--seed", "22")
    assert (tmp_path / "d" / "results.parquet").read_bytes() != a
    assert other["seed"] == 22


def test_fast_and_reference_engines_agree(tmp_path: Path) -> None:
    from sitl.sweep.campaign import run_sweep
    from sitl.sweep.spec import load_spec

    spec = load_spec(str(_write_spec(tmp_path)))
    fast = run_sweep(spec, workers=0, engine="fast").results
    ref = run_sweep(spec, workers=0, engine="reference").results
    for f, r in zip(fast, ref, strict=True):
        assert (f.index, f.controller, f.metrics.exit_status) == (
            r.index, r.controller, r.metrics.exit_status)
        for key in ("rmse_m", "max_error_m", "max_tilt_deg", "sim_time_s"):
            a, b = getattr(f.metrics, key), getattr(r.metrics, key)
            assert a == pytest.approx(b, rel=1e-9, abs=1e-9, nan_ok=True), key


def _without_paths(summary: dict) -> list[dict]:
    return [{**c, "worst": [{k: v for k, v in w.items() if k not in ("file", "command")}
                            for w in c["worst"]]} for c in summary["controllers"]]


@pytest.mark.slow
def test_a_worker_killed_mid_sweep_loses_no_flight(tmp_path: Path) -> None:
    from dataclasses import replace

    from sitl.sweep.campaign import run_sweep
    from sitl.sweep.spec import load_spec

    spec = load_spec(str(_write_spec(tmp_path)))
    spec = replace(spec, controllers=("default",), vehicles=16, chunk_size=1)
    expected = run_sweep(spec, workers=0)
    from distributed import Client

    done: list[int] = []
    held: list[str] = []          # chunks on w0 (running, or finished there) when it died
    with loopback_cluster(2, tmp_path / "dask") as cluster, Client(cluster.address) as probe:
        w0 = next(a for a, w in probe.scheduler_info()["workers"].items() if w["name"] == "w0")

        def on_done(n: int) -> None:
            done.append(n)
            if len(done) == 2:            # both workers are busy: kill one mid-chunk
                held.extend(probe.processing([w0])[w0])
                held.extend(probe.has_what([w0])[w0])
                cluster.kill_worker(0)
        got = run_sweep(spec, workers=0, scheduler=cluster.address, on_done=on_done)
        assert cluster.workers[0].poll() is not None and cluster.workers[1].poll() is None
    assert held, "the killed worker held no chunk: nothing was lost to recompute"
    assert len(done) == 16 and sum(done) == 16                # every chunk finished once
    assert deterministic(got.results) == deterministic(expected.results)


def _sweep_losing_its_only_worker(tmp_path: Path, *, kill_at: int,
                                  pause_s: float = 0.0) -> tuple[list[int], str, float]:
    """Sweep 8 one-flight chunks on a one-worker cluster whose worker is killed when the
    ``kill_at``-th result arrives (after a ``pause_s`` pause at the first); with a 3 s worker
    wait. Returns the results' flight counts, the error's text and the time it took [s]."""
    from dataclasses import replace

    from flightcore.errors import FlightcoreError
    from sitl.sweep.campaign import run_sweep
    from sitl.sweep.spec import load_spec

    spec = replace(load_spec(str(_write_spec(tmp_path))), controllers=("default",),
                   vehicles=8, chunk_size=1)
    done: list[int] = []
    with loopback_cluster(1, tmp_path / "dask") as cluster:
        def on_done(n: int) -> None:
            done.append(n)
            if len(done) == 1:
                time.sleep(pause_s)
            if len(done) == kill_at:
                cluster.kill_worker(0)
        t0 = time.monotonic()
        with pytest.raises(FlightcoreError, match="no worker for 3 s") as err:
            run_sweep(spec, workers=0, scheduler=cluster.address, on_done=on_done,
                      worker_wait_s=3.0)
        waited = time.monotonic() - t0
    return done, str(err.value), waited


@pytest.mark.slow
def test_every_worker_dead_is_a_clear_error_not_a_hang(tmp_path: Path) -> None:
    """The only worker dies mid-sweep and none comes back: the sweep fails, saying so and how
    many flights finished, once --worker-wait has passed (Dask alone would wait forever)."""
    done, message, waited = _sweep_losing_its_only_worker(tmp_path, kill_at=1)
    assert f"{sum(done)} of 8 flights finished" in message, message
    assert waited < 90.0, waited        # bounded: the worker wait plus Dask noticing the death


@pytest.mark.slow
def test_a_result_lost_with_its_worker_is_waited_for_not_hung_on(tmp_path: Path) -> None:
    """Chunks that finished on the worker, which then dies before their results are fetched:
    the results lived on that worker, so fetching one waits for a recomputation that needs a
    worker (it blocked forever once under load). Now the wait is bounded like any other.
    The 8 s pause lets the worker finish more chunks, so the next wait returns them together,
    and the worker dies while the first of them is taken."""
    done, message, waited = _sweep_losing_its_only_worker(tmp_path, kill_at=2, pause_s=8.0)
    assert f"{sum(done)} of 8 flights finished" in message, message
    assert waited < 120.0, waited


def test_sweep_on_sensor_models_and_exact_replay(tmp_path: Path) -> None:
    # --sensors flies every flight on the sensor models and the estimator; a worst case's
    # scenario file carries the suite, so its printed command replays it bit for bit.
    spec = _write_spec(tmp_path, SPEC.replace('controllers = ["default", "paper"]',
                                              'controllers = ["default"]')
                       .replace("vehicles = 6", "vehicles = 3").replace("worst = 2", "worst = 1"))
    summary = _sweep(spec, tmp_path / "sensed", "--workers", "0", "--sensors", "mocap")
    assert summary["sensors"] == ["mocap"]
    (c,) = summary["controllers"]
    assert c["flights"] == 3 and len(c["worst"]) == 1
    w = c["worst"][0]
    assert 'suite = "mocap"' in Path(w["file"]).read_text()
    argv = shlex.split(w["command"])
    replay = _flightcore(*argv[1:], "--json")
    assert replay.returncode in (0, 1), replay.stderr
    got = json.loads(replay.stdout)
    assert got["rmse_m"] == w["rmse_m"] and got["exit_status"] == w["exit_status"]
    ideal = _sweep(spec, tmp_path / "ideal", "--workers", "0")
    assert ideal["sensors"] == ["ideal"]
    assert ideal["controllers"][0]["rmse_m"] != c["rmse_m"]           # the sensors are flown
