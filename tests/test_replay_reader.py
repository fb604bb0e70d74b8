"""The streaming tlog reader: parity with pymavlink, and robustness to damaged files.

Damage is applied to real pymavlink-encoded fleet telemetry at random places (seeded cases):
garbage between records, flipped payload bytes (CRC errors), cuts in the middle of a packet,
unknown message ids, signed MAVLink 2 and MAVLink 1 packets. Every untouched record must come
back byte for byte, damaged ones never, and the skip counters must say exactly what was done.
"""

from __future__ import annotations

import struct

import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from fleetctl.logs.synth import write_synthetic_tlog
from fleetctl.logs.tlog_reader import KNOWN, TlogReader


@pytest.fixture(scope="module")
def fleet_tlog(tmp_path_factory):
    path = tmp_path_factory.mktemp("tlog") / "fleet.tlog"
    truth = write_synthetic_tlog(path, n_vehicles=3, duration=5.0)
    return path, truth


def split_records(data: bytes) -> list[tuple[int, bytes]]:
    """(timestamp, packet) of a clean tlog, using the packet lengths in the headers."""
    out, pos = [], 0
    while pos < len(data):
        ts = struct.unpack(">Q", data[pos:pos + 8])[0]
        magic, ln = data[pos + 8], data[pos + 9]
        total = (6 if magic == 0xFE else 10) + ln + 2 + (13 if magic == 0xFD and data[pos + 10] & 1 else 0)
        out.append((ts, data[pos + 8:pos + 8 + total]))
        pos += 8 + total
    return out


def read_all(path, chunk_bytes=4 << 20):
    r = TlogReader(path, chunk_bytes=chunk_bytes)
    recs = []
    for b in r.batches():
        recs += [(int(b.ts_us[k]), b.packet(k)) for k in range(len(b))]
    return recs, r.stats


def test_decoded_values_equal_pymavlink(fleet_tlog):
    path, truth = fleet_tlog
    r = TlogReader(path)
    got = {}
    for b in r.batches():
        for name, arr in b.messages.items():
            got.setdefault(name, []).append(arr)
    m = mavutil.mavlink_connection(str(path))
    ref = {}
    while True:
        msg = m.recv_match()
        if msg is None:
            break
        ref.setdefault(msg.get_type(), []).append(msg)
    assert r.stats.packets_ok == sum(len(v) for v in ref.values()) == truth.n_messages
    for name in ("LOCAL_POSITION_NED", "HEARTBEAT", "ATTITUDE", "GLOBAL_POSITION_INT", "SET_POSITION_TARGET_LOCAL_NED"):
        arr = np.concatenate(got[name])
        msgs = ref[name]
        assert arr.size == len(msgs)
        np.testing.assert_array_equal(arr["t"], [x._timestamp for x in msgs])
        np.testing.assert_array_equal(arr["sysid"], [x.get_srcSystem() for x in msgs])
        for field in msgs[0].get_fieldnames():
            np.testing.assert_array_equal(arr[field], [getattr(x, field) for x in msgs], err_msg=f"{name}.{field}")


def test_chunk_size_does_not_change_the_result(fleet_tlog):
    path, _ = fleet_tlog
    big, st_big = read_all(path)
    for chunk in (300, 1021, 4096):
        small, st = read_all(path, chunk_bytes=chunk)
        assert small == big
        assert st.to_dict() == st_big.to_dict()


def _unknown_packet(seq: int) -> bytes:
    """A well-framed MAVLink 2 packet with an id no dialect knows (CRC cannot be checked)."""
    mid = 40000
    assert not KNOWN[mid]
    payload = bytes(range(7))
    hdr = bytes([0xFD, len(payload), 0, 0, seq & 0xFF, 9, 1, mid & 0xFF, (mid >> 8) & 0xFF, mid >> 16])
    return hdr + payload + b"\x12\x34"


@pytest.mark.parametrize("seed", range(12))
def test_damaged_copies_replay_what_is_valid(fleet_tlog, tmp_path, seed):
    path, _ = fleet_tlog
    rng = np.random.default_rng(seed)
    recs = split_records(path.read_bytes())
    n = len(recs)
    garbage_at = set(rng.choice(n, size=8, replace=False).tolist())
    crc_at = set(rng.choice(n, size=6, replace=False).tolist()) - garbage_at
    unknown_at = set(rng.choice(n, size=3, replace=False).tolist())
    out = bytearray()
    expect = []
    n_garbage = 0
    for k, (ts, pkt) in enumerate(recs):
        if k in crc_at:
            bad = bytearray(pkt)
            hdr = 6 if pkt[0] == 0xFE else 10
            j = hdr + int(rng.integers(0, max(1, pkt[1])))  # a payload (or CRC) byte
            bad[j] ^= 1 + int(rng.integers(0, 255))
            out += struct.pack(">Q", ts) + bad
        else:
            out += struct.pack(">Q", ts) + pkt
            expect.append((ts, pkt))
        if k in unknown_at:
            u = _unknown_packet(k)
            out += struct.pack(">Q", ts) + u
            expect.append((ts, u))
        if k in garbage_at:
            g = rng.integers(0, 256, size=int(rng.integers(1, 40)), dtype=np.uint8).tobytes()
            out += g
            n_garbage += len(g)
    # a last record cut in the middle of its packet
    last_ts, last_pkt = recs[-1]
    cut = int(rng.integers(1, len(last_pkt)))
    body = bytes(out) + struct.pack(">Q", last_ts + 1) + last_pkt[:cut]
    damaged = tmp_path / "damaged.tlog"
    damaged.write_bytes(body)
    got, st = read_all(damaged, chunk_bytes=int(rng.integers(500, 5000)))
    got_set, expect_set = set(got), set(expect)
    # every untouched record is recovered, in order, and nothing damaged is returned
    assert got == expect
    assert got_set == expect_set
    assert st.crc_packets == len(crc_at)
    assert st.unknown_id_packets == len(unknown_at)
    assert st.truncated_packets == 1 and st.truncated_bytes == 8 + cut
    kept_bytes = sum(8 + len(p) for _, p in got)
    assert kept_bytes + st.bytes_skipped == len(body)
    # garbage = what was inserted + the damaged records (rescanned byte by byte)
    assert st.garbage_bytes == n_garbage + sum(8 + len(recs[k][1]) for k in crc_at)
    assert st.packets_skipped == len(crc_at) + 1


def test_signed_and_v1_packets(tmp_path):
    key = bytes(range(32))
    mav2 = mavlink.MAVLink(None, srcSystem=3, srcComponent=1)
    mav2.signing.secret_key = key
    mav2.signing.sign_outgoing = True
    mav2.signing.link_id = 1
    mav2.signing.timestamp = 1000
    mav1 = mavlink.MAVLink(None, srcSystem=4, srcComponent=1)
    mav1.WIRE_PROTOCOL_VERSION = "1.0"
    data = b""
    packets = []
    for k in range(20):
        m = mav2.local_position_ned_encode(k, 1.0 * k, 2.0, -3.0, 0.5, 0.0, 0.0)
        p = m.pack(mav2)
        mav2.seq += 1
        assert p[2] & 1  # signed
        packets.append(p)
        q = mavlink.MAVLink_heartbeat_message(2, 12, 129, 6 << 16, 4, 3).pack(mav1, force_mavlink1=True)
        assert q[0] == 0xFE
        packets.append(q)
    for k, p in enumerate(packets):
        data += struct.pack(">Q", int(1.7e15) + 1000 * k) + p
    path = tmp_path / "mixed.tlog"
    path.write_bytes(data)
    got, st = read_all(path)
    assert [p for _, p in got] == packets
    assert st.packets_ok == 40 and st.bytes_skipped == 0
    r = TlogReader(path)
    b = next(iter(r.batches()))
    lp = b.messages["LOCAL_POSITION_NED"]
    np.testing.assert_allclose(lp["x"], np.arange(20.0))
    assert (lp["sysid"] == 3).all()
    hb = b.messages["HEARTBEAT"]
    assert (hb["custom_mode"] == 6 << 16).all() and (hb["sysid"] == 4).all()


def test_pure_garbage_and_empty_files(tmp_path):
    rng = np.random.default_rng(1)
    p = tmp_path / "g.tlog"
    p.write_bytes(rng.integers(0, 256, 5000, dtype=np.uint8).tobytes())
    got, st = read_all(p)
    assert got == [] and st.bytes_skipped == 5000
    e = tmp_path / "e.tlog"
    e.write_bytes(b"")
    got, st = read_all(e)
    assert got == [] and st.bytes_total == 0
