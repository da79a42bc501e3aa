"""The columnar reader against pymavlink: same messages, same counts, same field values."""

from __future__ import annotations

import contextlib
import struct
from pathlib import Path

import numpy as np
import pytest

from tools.logs import Status, TlogError, read_tlog
from tools.logs.crc import x25
from tools.logs.dialect import load_dialect
from tools.logs.reference import compare_with_pymavlink, pymavlink_counts
from tools.logs.synth import Protocol, TlogWriter, write_synthetic_flight

T0 = 1_700_000_000_000_000


@pytest.fixture(scope="module")
def flights(tmp_path_factory: pytest.TempPathFactory) -> dict[Protocol, Path]:
    d = tmp_path_factory.mktemp("flights")
    out = {}
    for proto in Protocol:
        out[proto] = d / f"{proto.name}.tlog"
        write_synthetic_flight(out[proto], protocol=proto)
    return out


@pytest.mark.slow
@pytest.mark.parametrize("proto", list(Protocol))
def test_generated_flight_is_field_exact(flights: dict[Protocol, Path], proto: Protocol) -> None:
    log = read_tlog(flights[proto])
    assert log.bad_data == 0 and log.trailing == 0 and not log.warnings
    assert compare_with_pymavlink(flights[proto], log) == []
    table = log["ATTITUDE"]
    assert set(table.version.tolist()) == {1 if proto is Protocol.V1 else 2}
    assert bool(table.signed.all()) is (proto is Protocol.V2_SIGNED)


def _frame(spec_id: int, payload: bytes, seq: int, v2: bool, signed: bool = False) -> bytes:
    """A frame with a correct checksum built by hand (payload already truncated for v2)."""
    spec = load_dialect().by_id[spec_id]
    if v2:
        flags = 1 if signed else 0
        header = bytes([0xFD, len(payload), flags, 0, seq, 7, 1]) + spec_id.to_bytes(3, "little")
    else:
        header = bytes([0xFE, len(payload), seq, 7, 1, spec_id])
    crc = x25(header[1:] + payload, spec.crc_extra)
    return header + payload + struct.pack("<H", crc) + (bytes(13) if signed else b"")


def test_every_message_type_random_payloads_exact(tmp_path: Path) -> None:
    """Random bytes in every field of every message of the dialect (NaNs, non-ASCII text,
    truncated MAVLink 2 payloads, MAVLink 1 frames) decode exactly as pymavlink's."""
    rng = np.random.default_rng(5)
    dialect = load_dialect()
    path = tmp_path / "all_types.tlog"
    n = 0
    with path.open("wb") as f:
        for msgid, spec in sorted(dialect.by_id.items()):
            for k in range(3):
                payload = bytearray(rng.integers(0, 256, spec.size, dtype=np.uint8).tobytes())
                v2 = msgid > 255 or k != 2
                if v2 and k == 1:   # trailing-zero truncation as MAVLink 2 senders do
                    cut = int(rng.integers(1, spec.size + 1))
                    payload = payload[:cut].rstrip(b"\x00") or b"\x00"
                frame = _frame(msgid, bytes(payload), n % 256, v2, signed=k == 0 and v2)
                f.write(struct.pack(">Q", T0 + 1000 * n) + frame)
                n += 1
    log = read_tlog(path)
    # pymavlink asks for 12 bytes after a MAVLink 2 frame, so a MAVLink 1 frame shorter than
    # that swallows part of the next timestamp: a few BAD_DATA and lost messages, also ours.
    assert log.messages_total > 0.95 * n
    assert compare_with_pymavlink(path, log) == []


def _corrupt(data: bytes, rng: np.random.Generator, n_ops: int) -> bytes:
    buf = bytearray(data)
    for _ in range(n_ops):
        op = int(rng.integers(0, 5))
        at = int(rng.integers(0, len(buf)))
        if op == 0:    # garbage between or inside records
            buf[at:at] = rng.integers(0, 256, int(rng.integers(1, 40)), dtype=np.uint8).tobytes()
        elif op == 1:  # bit flip
            buf[at] ^= 1 << int(rng.integers(0, 8))
        elif op == 2:  # lost bytes
            del buf[at: at + int(rng.integers(1, 30))]
        elif op == 3:  # a stray start marker
            buf[at:at] = bytes([int(rng.choice([0xFD, 0xFE]))])
        else:          # a timestamp far from the others
            buf[at:at] = struct.pack(">Q", int(rng.integers(0, 2**63)))
    return bytes(buf)


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(12))
def test_corrupted_logs_match_pymavlink_message_for_message(
        flights: dict[Protocol, Path], tmp_path: Path, seed: int) -> None:
    rng = np.random.default_rng(seed)
    proto = list(Protocol)[seed % 3]
    data = flights[proto].read_bytes()[: 60_000]
    path = tmp_path / f"corrupt{seed}.tlog"
    path.write_bytes(_corrupt(data, rng, n_ops=40))
    log = read_tlog(path)
    assert log.bad_data > 0
    assert compare_with_pymavlink(path, log) == []


def test_bad_frame_then_far_timestamp_needs_exact_resplit(tmp_path: Path) -> None:
    """A frame with a bad checksum followed by a timestamp days away: pymavlink rescans the
    timestamp byte by byte; the fast split guesses otherwise and must redo it exactly."""
    path = tmp_path / "resync.tlog"
    with TlogWriter(path) as w:
        for i in range(20):
            w.write(T0 + i * 10_000, 1, 1, "HEARTBEAT", type=2, autopilot=12, base_mode=1,
                    custom_mode=0, system_status=4, mavlink_version=3)
        frame = bytearray(w.write(T0, 1, 1, "ATTITUDE", skip=True, time_boot_ms=1, roll=0.1,
                                  pitch=0, yaw=0, rollspeed=0, pitchspeed=0, yawspeed=0))
        frame[-1] ^= 0xFF
        w.raw(T0 + 300_000, bytes(frame))
        for i in range(20):
            far = T0 + 10 * 86_400_000_000 if i == 0 else T0 + 400_000 + i * 10_000
            w.write(far, 1, 1, "HEARTBEAT", type=2, autopilot=12, base_mode=1, custom_mode=0,
                    system_status=4, mavlink_version=3)
    log = read_tlog(path)
    assert log.resplit
    assert compare_with_pymavlink(path, log) == []


def test_unknown_ids_are_counted_not_decoded(tmp_path: Path) -> None:
    path = tmp_path / "unknown.tlog"
    with TlogWriter(path) as w:
        for i in range(5):
            w.write(T0 + i, 1, 1, "HEARTBEAT", type=2, autopilot=12, base_mode=1,
                    custom_mode=0, system_status=4, mavlink_version=3)
            w.raw(T0 + i, bytes([0xFD, 3, 0, 0, i, 1, 1, 0x21, 0x43, 0x65, 1, 2, 3, 0, 0]))
    log = read_tlog(path)
    assert log.unknown == {0x654321: 5}
    assert log.counts == {"HEARTBEAT": 5, f"UNKNOWN_{0x654321}": 5}
    assert log.counts == {k: v for k, v in pymavlink_counts(path).items() if k != "BAD_DATA"}
    assert any("unknown ids" in w for w in log.warnings)


def test_truncated_log_gives_partial_results_and_a_warning(
        flights: dict[Protocol, Path], tmp_path: Path) -> None:
    data = flights[Protocol.V2].read_bytes()
    path = tmp_path / "cut.tlog"
    path.write_bytes(data[: len(data) // 2 + 7])
    log = read_tlog(path)
    assert log.trailing > 0
    assert any("truncated" in w for w in log.warnings)
    assert 0 < log.messages_total < read_tlog(flights[Protocol.V2]).messages_total
    assert compare_with_pymavlink(path, log) == []


def test_missing_empty_and_not_a_tlog_raise_clear_errors(tmp_path: Path) -> None:
    with pytest.raises(TlogError, match="no such file"):
        read_tlog(tmp_path / "nope.tlog")
    (tmp_path / "empty.tlog").write_bytes(b"")
    with pytest.raises(TlogError, match="empty file"):
        read_tlog(tmp_path / "empty.tlog")
    (tmp_path / "text.tlog").write_bytes(b"this is not a telemetry log\n" * 100)
    with pytest.raises(TlogError, match="not a MAVLink telemetry log"):
        read_tlog(tmp_path / "text.tlog")
    with pytest.raises(TlogError, match="is a directory"):
        read_tlog(tmp_path)
    (tmp_path / "tiny.tlog").write_bytes(b"\x00" * 5)
    with pytest.raises(TlogError, match="not a MAVLink telemetry log"):
        read_tlog(tmp_path / "tiny.tlog")


def test_type_filter_decodes_only_requested_but_counts_all(flights: dict[Protocol, Path]) -> None:
    log = read_tlog(flights[Protocol.V2], types=["ATTITUDE"])
    assert set(log.tables) == {"ATTITUDE"}
    assert log.counts["HEARTBEAT"] == 44
    with pytest.raises(TlogError, match="unknown message type"):
        read_tlog(flights[Protocol.V2], types=["NOT_A_MESSAGE"])


def test_columns_are_numpy_with_wire_types(flights: dict[Protocol, Path]) -> None:
    log = read_tlog(flights[Protocol.V2])
    att = log["ATTITUDE"]
    assert att["roll"].dtype == np.float32 and att["time_boot_ms"].dtype == np.uint32
    assert log["ATTITUDE_TARGET"]["q"].shape == (len(log["ATTITUDE_TARGET"]), 4)
    assert log["STATUSTEXT"]["text"][0] == "Armed by external command"
    assert np.all(np.diff(att.t_us.astype(np.int64)) > 0)
    assert log.events.status.max() == Status.DECODED
    with pytest.raises(TlogError, match="no GPS_RAW_INT"):
        log["GPS_RAW_INT"]


def test_random_bytes_never_crash(tmp_path: Path) -> None:
    """Arbitrary input gives a log (maybe of garbage) or a TlogError, nothing else."""
    from tools.logs.summary import summarize

    rng = np.random.default_rng(11)
    path = tmp_path / "random.tlog"
    for i in range(60):
        alphabet = np.arange(256) if i % 2 else np.array([0, 1, 0xFD, 0xFE, 0xFF])
        path.write_bytes(rng.choice(alphabet, int(rng.integers(0, 4000))).astype(np.uint8)
                         .tobytes())
        with contextlib.suppress(TlogError):
            summarize(read_tlog(path))
