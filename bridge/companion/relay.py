"""The GCS side of the companion: forwarding through the router, our HEARTBEAT and STATUSTEXT.

``Relay`` owns the GCS connection (an open pymavlink connection, any transport) and its receiver
thread. Messages from the GCS go to the autopilot through ``to_autopilot(frame)``; the caller
feeds the autopilot's messages in with ``from_autopilot(msg, t_rx_s)``. Both directions ask
the ``Router``. Mode-changing commands another component gets ACCEPTED by the autopilot are
noted (``takeover``) for the safety monitor. We appear as MAV_COMP_ID_ONBOARD_COMPUTER with a
1 Hz HEARTBEAT (MAV_TYPE_ONBOARD_CONTROLLER) and STATUSTEXT on every link we have.
"""

from __future__ import annotations

import struct
import threading
import time
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import common as mav

from bridge.companion.router import LinkId, Router, target_of
from bridge.companion.safety import takeover

STATUSTEXT_LEN = 50
LocalHandler = Callable[[Any, float], None]


class Relay:
    """GCS link <-> router <-> autopilot link.

    Parameters
    ----------
    gcs : pymavlink connection or None
        The open GCS connection (None: no GCS, only our own traffic to the autopilot).
    router : Router
        Routing decisions (its ``own`` ids are ours).
    to_autopilot : callable
        Writes an encoded frame on the autopilot link.
    on_local : callable, optional
        Called with GCS messages routed to us (``msg, t_rx_s``).
    """

    def __init__(self, gcs: Any | None, router: Router, to_autopilot: Callable[[bytes], None],
                 on_local: LocalHandler | None = None) -> None:
        self.gcs = gcs
        self.router = router
        self.to_autopilot = to_autopilot
        self.on_local = on_local
        self.takeover = ""
        self.forwarded = {LinkId.AUTOPILOT: 0, LinkId.GCS: 0}
        self.errors = 0
        self._pending: dict[tuple[int, int, int], tuple[float, float]] = {}
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    # -- lifecycle ---------------------------------------------------------------------------
    def start(self) -> None:
        if self.gcs is None:
            return
        self._thread = threading.Thread(target=self._run, name="companion-gcs", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        if self.gcs is not None:
            self.gcs.close()

    # -- GCS -> autopilot ----------------------------------------------------------------------
    def _run(self) -> None:
        next_hb = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            if now >= next_hb:
                next_hb = now + 1.0
                self.heartbeat()
            try:
                msg = self.gcs.recv_match(blocking=True, timeout=0.05)
            except (OSError, ValueError, struct.error):
                self.errors += 1
                time.sleep(0.05)
                continue
            if msg is None or msg.get_type() == "BAD_DATA":
                continue
            self.from_gcs(msg, time.monotonic())

    def from_gcs(self, msg: Any, t_rx_s: float) -> None:
        """Route one message that arrived from the GCS."""
        route = self.router.route(LinkId.GCS, msg.get_srcSystem(), msg.get_srcComponent(),
                                  msg.get_msgId(), target_of(msg))
        if LinkId.AUTOPILOT in route.links:
            self._note_command(msg)
            try:
                self.to_autopilot(msg.get_msgbuf())
                self.forwarded[LinkId.AUTOPILOT] += 1
            except OSError:
                self.errors += 1
        if route.local and self.on_local is not None:
            self.on_local(msg, t_rx_s)

    def _note_command(self, msg: Any) -> None:
        if msg.get_type() in ("COMMAND_LONG", "COMMAND_INT"):
            key = (msg.get_srcSystem(), msg.get_srcComponent(), msg.command)
            self._pending[key] = (msg.param2, msg.param3)

    # -- autopilot -> GCS ----------------------------------------------------------------------
    def from_autopilot(self, msg: Any, _t_rx_s: float) -> None:
        """Route one message that arrived from the autopilot (a tap on its link)."""
        if msg.get_type() == "BAD_DATA":
            return
        route = self.router.route(LinkId.AUTOPILOT, msg.get_srcSystem(),
                                  msg.get_srcComponent(), msg.get_msgId(), target_of(msg))
        if msg.get_type() == "COMMAND_ACK":
            self._note_ack(msg)
        if LinkId.GCS in route.links and self.gcs is not None:
            try:
                with self._lock:
                    self.gcs.write(msg.get_msgbuf())
                self.forwarded[LinkId.GCS] += 1
            except OSError:
                self.errors += 1

    def _note_ack(self, msg: Any) -> None:
        key = (msg.target_system, msg.target_component, msg.command)
        args = self._pending.pop(key, None)
        if args is None or msg.result != mav.MAV_RESULT_ACCEPTED:
            return
        what = takeover(msg.command, *args)
        if what:
            self.takeover = f"{what} ({msg.target_system}/{msg.target_component})"

    # -- our own messages ----------------------------------------------------------------------
    def heartbeat(self) -> None:
        """Our HEARTBEAT on the GCS link (the autopilot link sends its own)."""
        self._send_gcs("heartbeat_send", mav.MAV_TYPE_ONBOARD_CONTROLLER,
                       mav.MAV_AUTOPILOT_INVALID, 0, 0, mav.MAV_STATE_ACTIVE)

    def statustext(self, severity: int, text: str) -> None:
        """STATUSTEXT on the GCS link (50 characters at most; longer text is cut)."""
        self._send_gcs("statustext_send", severity, text[:STATUSTEXT_LEN].encode())

    def _send_gcs(self, method: str, *args: Any) -> None:
        if self.gcs is None:
            return
        try:
            with self._lock:
                getattr(self.gcs.mav, method)(*args)
        except OSError:
            self.errors += 1


def statustext_chunks(text: str, width: int = STATUSTEXT_LEN) -> list[str]:
    """``text`` split on words into STATUSTEXT-sized pieces."""
    out: list[str] = []
    line = ""
    for word in text.split():
        if line and len(line) + 1 + len(word) > width:
            out.append(line)
            line = word
        else:
            line = f"{line} {word}" if line else word
    if line:
        out.append(line)
    return [piece[:width] for piece in out] or [""]
