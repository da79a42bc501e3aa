"""MAVLink 2 signing on the SITL links (DESIGN §3): signed commands accepted, unsigned and
badly signed ones dropped and counted, replays rejected."""

from __future__ import annotations

import hashlib
import json
import math
import time
from pathlib import Path

from tests.integration.test_sitl_pymavlink import Sitl

NAN = math.nan


def _request_version(s: Sitl) -> bool:
    s.conn.mav.command_long_send(7, 1, 512, 0, 148, NAN, NAN, NAN, NAN, NAN, NAN)
    return s.recv("AUTOPILOT_VERSION", 1.5) is not None


def test_signing(tmp_path: Path) -> None:
    s = Sitl(tmp_path, "--signing-key", "correct horse")
    try:
        assert s.first_hb is not None and s.first_hb.get_msgbuf()[2] & 1   # signed (incompat)
        assert not _request_version(s)                               # unsigned: dropped
        s.conn.setup_signing(hashlib.sha256(b"wrong").digest(), sign_outgoing=True)
        assert not _request_version(s)                               # bad signature
        s.conn.setup_signing(hashlib.sha256(b"correct horse").digest(), sign_outgoing=True)
        assert _request_version(s)                                   # signed: answered
        # replay: the same signed packet again is rejected
        msg = s.conn.mav.command_long_encode(7, 1, 512, 0, 148, NAN, NAN, NAN, NAN, NAN, NAN)
        buf = msg.pack(s.conn.mav)
        s.conn.write(buf)
        assert s.recv("AUTOPILOT_VERSION", 1.5) is not None
        time.sleep(0.2)
        s.conn.write(buf)
        assert s.recv("AUTOPILOT_VERSION", 1.5) is None
    finally:
        s.close()
    stats = json.loads(s.stats.read_text())["signing"]["api"]
    assert stats["goodsig"] >= 2 and stats["rejected"] >= 2 and stats["badsig"] >= 2
