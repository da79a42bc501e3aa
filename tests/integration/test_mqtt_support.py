"""Helpers for the MQTT bridge tests (no tests here): a real mosquitto, a fake PX4 vehicle over
real UDP, a threaded paho subscriber and the ``flightcore mqtt`` subprocess. Every wait is
bounded."""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bridge.modes import px4_custom_mode
from tests.conftest import REPO, STARTUP_S, require_tool
from tests.ports import free_port

LOCALHOST = "127.0.0.1"
PX4_AUTO_LOITER = px4_custom_mode("AUTO.LOITER")
PX4_AUTO_LAND = px4_custom_mode("AUTO.LAND")


def mosquitto_path() -> str | None:
    return shutil.which("mosquitto") or (
        "/usr/sbin/mosquitto" if os.access("/usr/sbin/mosquitto", os.X_OK) else None)


def require_mosquitto() -> str:
    path = mosquitto_path()
    require_tool(shutil.which("mosquitto") is not None or path is not None, "mosquitto")
    assert path is not None
    return path


def wait_until(pred: Callable[[], Any], timeout_s: float, what: str,
               step_s: float = 0.02) -> Any:
    """Poll ``pred`` until it returns something truthy; AssertionError after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while True:
        v = pred()
        if v:
            return v
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(step_s)


class Mosquitto:
    """``mosquitto -p PORT`` (loopback, anonymous) as a subprocess."""

    def __init__(self, port: int | None = None, config: Path | None = None) -> None:
        self.path = require_mosquitto()
        self.port = port or free_port()
        self.config = config           # a config file must hold its own "listener PORT ..."
        self.proc: subprocess.Popen[bytes] | None = None

    def start(self, timeout_s: float = 10.0) -> Mosquitto:
        args = ["-c", str(self.config)] if self.config else ["-p", str(self.port)]
        self.proc = subprocess.Popen([self.path, *args],
                                     stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                     stderr=subprocess.PIPE)

        def accepting() -> bool:
            assert self.proc is not None
            if self.proc.poll() is not None:
                err = self.proc.stderr.read().decode() if self.proc.stderr else ""
                raise AssertionError(f"mosquitto exited {self.proc.returncode}: {err}")
            with socket.socket() as s:
                s.settimeout(0.2)
                return s.connect_ex((LOCALHOST, self.port)) == 0

        wait_until(accepting, timeout_s, f"mosquitto on port {self.port}")
        return self

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(5.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5.0)
        if self.proc is not None and self.proc.stderr:
            self.proc.stderr.close()

    @property
    def broker(self) -> str:
        return f"{LOCALHOST}:{self.port}"

    def __enter__(self) -> Mosquitto:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


@dataclass
class Received:
    topic: str
    payload: bytes
    retain: bool
    at: float          # time.monotonic() when the tap got it

    def json(self) -> Any:
        return json.loads(self.payload)


class MqttTap:
    """A threaded paho subscriber collecting every message under ``topic``."""

    def __init__(self, port: int, topic: str = "#",
                 auth: tuple[str, str] | None = None) -> None:
        import paho.mqtt.client as mqtt
        self.messages: list[Received] = []
        self._lock = threading.Lock()
        self._subscribed = threading.Event()
        self.client = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2,
                                  client_id=f"tap-{os.getpid()}-{id(self)}")
        if auth is not None:
            self.client.username_pw_set(*auth)
        self.client.on_message = self._on_message
        self.client.on_subscribe = lambda *a: self._subscribed.set()
        self.client.on_connect = lambda c, *a: c.subscribe(topic, qos=1)
        self.port = port

    def _on_message(self, client: Any, userdata: Any, msg: Any) -> None:
        with self._lock:
            self.messages.append(Received(msg.topic, bytes(msg.payload), bool(msg.retain),
                                          time.monotonic()))

    def start(self, timeout_s: float = 10.0) -> MqttTap:
        self.client.connect(LOCALHOST, self.port, keepalive=30)
        self.client.loop_start()
        if not self._subscribed.wait(timeout_s):
            raise AssertionError("tap: no SUBACK")
        return self

    def stop(self) -> None:
        with contextlib.suppress(Exception):
            self.client.disconnect()
        self.client.loop_stop()

    def publish(self, topic: str, payload: bytes | str, retain: bool = False) -> None:
        self.client.publish(topic, payload, qos=1, retain=retain).wait_for_publish(5.0)

    def on(self, topic: str) -> list[Received]:
        with self._lock:
            return [m for m in self.messages if m.topic == topic]

    def wait(self, topic: str, pred: Callable[[Received], bool] = lambda m: True,
             timeout_s: float = 60.0, after: float = 0.0) -> Received:
        """First message on ``topic`` received after ``after`` (monotonic) with ``pred``."""
        def find() -> Received | None:
            for m in self.on(topic):
                if m.at >= after and pred(m):
                    return m
            return None
        try:
            return wait_until(find, timeout_s, f"MQTT {topic}")
        except AssertionError:
            seen = sorted({m.topic for m in self.messages})
            last = self.on(topic)[-1:] or None
            raise AssertionError(f"timed out after {timeout_s} s waiting for {topic}; "
                                 f"last there: {last}; topics seen: {seen}") from None

    def __enter__(self) -> MqttTap:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


@dataclass
class FakeVehicle:
    """A PX4-like sender over real UDP: HEARTBEAT (autopilot 12, type 2), ATTITUDE,
    ATTITUDE_QUATERNION, LOCAL_POSITION_NED with NaN velocity, STATUSTEXT on demand.
    COMMAND_LONG received back are recorded (and ARM/DISARM acknowledged and applied)."""

    target_port: int
    sysid: int = 1
    attitude_hz: float = 100.0
    custom_mode: int = PX4_AUTO_LOITER
    armed: bool = False
    heartbeats: bool = True
    commands: list[Any] = field(default_factory=list)
    sent: dict[str, int] = field(default_factory=dict)
    _stop: threading.Event = field(default_factory=threading.Event)
    _thread: threading.Thread | None = None
    conn: Any = None

    def start(self) -> FakeVehicle:
        os.environ.setdefault("MAVLINK20", "1")
        from pymavlink import mavutil
        self.conn = mavutil.mavlink_connection(f"udpout:{LOCALHOST}:{self.target_port}",
                                               source_system=self.sysid, source_component=1,
                                               dialect="common")
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()
        return self

    def _count(self, name: str) -> None:
        self.sent[name] = self.sent.get(name, 0) + 1

    def heartbeat(self) -> None:
        base = 1 | (128 if self.armed else 0) | (4 | 8 | 16)
        self.conn.mav.heartbeat_send(2, 12, base, self.custom_mode, 4 if self.armed else 3)
        self._count("HEARTBEAT")

    def statustext(self, text: str, severity: int = 6) -> None:
        self.conn.mav.statustext_send(severity, text.encode())
        self._count("STATUSTEXT")

    def _run(self) -> None:
        start = time.monotonic()
        next_hb = start
        period = 1.0 / self.attitude_hz
        k = 0
        while not self._stop.is_set():
            now = time.monotonic()
            if self.heartbeats and now >= next_hb:
                self.heartbeat()
                next_hb += 1.0
            ms = int((now - start) * 1000)
            self.conn.mav.attitude_send(ms, 0.1, -0.2, 1.5, 0.01, 0.02, 0.03)
            self._count("ATTITUDE")
            if k % 3 == 0:
                self.conn.mav.local_position_ned_send(ms, 1.0, 2.0, -3.0, math.nan, math.nan,
                                                      0.0)
                self._count("LOCAL_POSITION_NED")
                self.conn.mav.attitude_quaternion_send(ms, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                                                       [0.0, 0.0, 0.0, 0.0])
                self._count("ATTITUDE_QUATERNION")
            k += 1
            self._poll()
            self._stop.wait(max(0.0, start + k * period - time.monotonic()))

    def _poll(self) -> None:
        while True:
            msg = self.conn.recv_match(blocking=False)
            if msg is None:
                return
            if msg.get_type() == "COMMAND_LONG":
                self.commands.append(msg)
                if msg.command == 400:
                    self.armed = msg.param1 == 1.0
                    self.heartbeat()
                self.conn.mav.command_ack_send(msg.command, 0)

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5.0)
        if self.conn is not None:
            self.conn.close()

    def __enter__(self) -> FakeVehicle:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


class BridgeProc:
    """``flightcore mqtt`` as a subprocess (``python -m tools.cli mqtt ...``)."""

    def __init__(self, broker: str, *extra: str, mav_port: int | None = None,
                 stats: Path | None = None, connect: str | None = None,
                 env: dict[str, str] | None = None) -> None:
        self.env = env or {}
        self.mav_port = mav_port or free_port()
        self.stats_path = stats
        self.cmd = [sys.executable, "-m", "tools.cli", "mqtt", "--connect",
                    connect or f"udpin:{LOCALHOST}:{self.mav_port}", "--broker", broker,
                    "-v", *extra]
        if stats is not None:
            self.cmd += ["--stats-json", str(stats)]
        self.proc: subprocess.Popen[str] | None = None
        self.out: list[str] = []
        self.err: list[str] = []
        self._threads: list[threading.Thread] = []

    def start(self) -> BridgeProc:
        env = dict(os.environ, PYTHONUNBUFFERED="1", **self.env)
        self.proc = subprocess.Popen(self.cmd, cwd=REPO, env=env, text=True,
                                     stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, bufsize=1)
        for stream, sink in ((self.proc.stdout, self.out), (self.proc.stderr, self.err)):
            t = threading.Thread(target=self._drain, args=(stream, sink), daemon=True)
            t.start()
            self._threads.append(t)
        return self

    @staticmethod
    def _drain(stream: Any, sink: list[str]) -> None:
        for line in stream:
            sink.append(line)
        stream.close()

    def wait_ready(self, timeout_s: float = STARTUP_S) -> None:
        def ready() -> bool:
            if self.proc is not None and self.proc.poll() is not None:
                raise AssertionError(f"flightcore mqtt exited {self.proc.returncode}\n"
                                     f"{self.output()}")
            return any("flightcore mqtt: ready" in line for line in self.out)
        wait_until(ready, timeout_s, "flightcore mqtt ready line")

    def output(self) -> str:
        return "--- stdout ---\n" + "".join(self.out) + "--- stderr ---\n" + "".join(self.err)

    def wait(self, timeout_s: float = 20.0) -> int:
        assert self.proc is not None
        try:
            rc = self.proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.kill()
            raise AssertionError(f"flightcore mqtt did not exit\n{self.output()}") from None
        for t in self._threads:
            t.join(2.0)
        return rc

    def interrupt(self, timeout_s: float = 15.0) -> int:
        assert self.proc is not None
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
        return self.wait(timeout_s)

    def kill(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            with contextlib.suppress(subprocess.TimeoutExpired):
                self.proc.wait(5.0)

    def stats(self) -> dict[str, Any]:
        assert self.stats_path is not None
        return json.loads(self.stats_path.read_text())

    def __enter__(self) -> BridgeProc:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        if self.proc is not None and self.proc.poll() is None:
            with contextlib.suppress(AssertionError):
                self.interrupt()
        self.kill()


def bench(n: int = 20000, send_hz: float = 5000.0) -> str:
    """Blast ``n`` ATTITUDE at ``send_hz`` over UDP into ``flightcore mqtt --rate 0`` and count
    what a subscriber gets; also the receive -> subscriber latency from the payload's ``t``.

    ``python -m tests.integration.test_mqtt_support [N] [SEND_HZ]`` (needs mosquitto).
    """
    import statistics
    import tempfile

    from pymavlink import mavutil
    topic = "flightcore/1/ATTITUDE"
    with tempfile.TemporaryDirectory() as tmp, Mosquitto() as mq, MqttTap(mq.port, topic) as tap:
        stats = Path(tmp) / "stats.json"
        with BridgeProc(mq.broker, "--rate", "0", "--queue", str(4 * n), stats=stats) as b:
            c = mavutil.mavlink_connection(f"udpout:{LOCALHOST}:{b.mav_port}", source_system=1,
                                           source_component=1, dialect="common")
            wait_until(lambda: (c.mav.heartbeat_send(2, 12, 29, 0, 3),
                                any("ready" in x for x in b.out))[1], 20.0, "ready", 0.2)
            t0 = time.monotonic()
            for k in range(n):
                c.mav.attitude_send(k, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0)
                ahead = t0 + (k + 1) / send_hz - time.monotonic()
                if ahead > 0.002:        # sleep in ~2 ms steps: the tap thread needs the GIL
                    time.sleep(ahead)
            sent_s = time.monotonic() - t0
            seen = [-1, time.monotonic()]

            def settled() -> bool:
                got = len(tap.on(topic))
                if got != seen[0]:
                    seen[:] = [got, time.monotonic()]
                return time.monotonic() - seen[1] > 1.0

            wait_until(settled, 120.0, "the subscriber to settle", 0.1)
            b.interrupt()
            c.close()
        s = json.loads(stats.read_text())
    msgs = tap.on(topic)
    span = msgs[-1].at - t0 if msgs else float("nan")
    wall = time.time() - time.monotonic()       # monotonic -> unix offset (same machine)
    lat = sorted(m.at + wall - json.loads(m.payload)["t"] for m in msgs)
    p = (lambda q: 1e3 * lat[min(len(lat) - 1, int(q * len(lat)))]) if lat else (lambda q: 0.0)
    return (f"sent {n} ATTITUDE in {sent_s:.2f} s ({n / sent_s:.0f}/s); bridge received "
            f"{s['received'] - s['by_type'].get('HEARTBEAT', 0)}, queue_dropped "
            f"{s['queue_dropped']}; subscriber got {len(msgs)} within {span:.2f} s of the first "
            f"send ({len(msgs) / span:.0f}/s); latency receive->subscriber median "
            f"{statistics.median(lat) * 1e3 if lat else 0:.1f} ms, p99 {p(0.99):.1f} ms")


if __name__ == "__main__":
    print(bench(*(int(a) if i == 0 else float(a) for i, a in enumerate(sys.argv[1:3]))))
