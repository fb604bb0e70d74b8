"""The batched numba MAVLink 2 packer is byte-for-byte pymavlink's encoder (incl. signing)."""

import struct

import numpy as np
from hypothesis import given, settings, strategies as st
from pymavlink.dialects.v20 import common as mavlink

from sitl_mock.endpoint.packer import Outbox, layout, sign_packet, x25crc
from sitl_mock.endpoint.telemetry import PRODUCERS

NAMES = sorted(set(PRODUCERS) | {"COMMAND_ACK", "PARAM_VALUE", "STATUSTEXT", "AUTOPILOT_VERSION",
                                 "TIMESYNC", "MISSION_COUNT", "MESSAGE_INTERVAL"})


def _random_record(lay, rng, m):
    rec = lay.empty(m)
    for name in lay.dtype.names:
        dt = lay.dtype.fields[name][0]
        base = dt.base
        shape = (m,) + dt.shape
        if base.kind == "S":
            L = base.itemsize
            vals = [bytes(rng.integers(97, 123, size=rng.integers(0, L + 1)).astype(np.uint8)) for _ in range(m)]
            rec[name] = vals
        elif base.kind == "f":
            v = rng.standard_normal(shape) * 10.0 ** rng.integers(-3, 4)
            v[rng.random(shape) < 0.3] = 0.0  # zeros exercise trailing-zero truncation
            rec[name] = v.astype(base)
        else:
            info = np.iinfo(base)
            v = rng.integers(info.min, info.max, size=shape, endpoint=True, dtype=base)
            v[rng.random(shape) < 0.3] = 0
            rec[name] = v
    return rec


def _pymavlink_pack(lay, rec_row, sysid, seq, key=None, ts=None):
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1)
    mav.seq = seq
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.link_id = 0
        mav.signing.timestamp = ts
    args = []
    for f in lay.cls.fieldnames:
        v = rec_row[f]
        if isinstance(v, np.ndarray):
            v = v.tolist()
        elif isinstance(v, bytes):
            v = v
        else:
            v = v.item()
        args.append(v)
    msg = lay.cls(*args)
    return msg.pack(mav)


@settings(max_examples=60, deadline=None)
@given(name=st.sampled_from(NAMES), seed=st.integers(0, 2**31), m=st.integers(1, 6),
       seq0=st.integers(0, 255))
def test_batched_packets_equal_pymavlink(name, seed, m, seq0):
    rng = np.random.default_rng(seed)
    lay = layout(name)
    rec = _random_record(lay, rng, m)
    sysids = rng.integers(1, 250, size=m).astype(np.uint8)
    ob = Outbox(sysids)
    ob.seq[:] = seq0
    ob.add(lay, np.arange(m), rec)
    for r in range(m):
        ref = _pymavlink_pack(lay, rec[r], int(sysids[r]), seq0)
        assert ob.take(r) == ref, (name, r)
    assert np.all(ob.seq == (seq0 + 1) % 256)


def test_several_messages_share_a_datagram_and_parse_back():
    ob = Outbox(np.array([7], dtype=np.uint8))
    rng = np.random.default_rng(1)
    sent = []
    for name in ("ATTITUDE", "LOCAL_POSITION_NED", "HEARTBEAT", "STATUSTEXT"):
        lay = layout(name)
        rec = _random_record(lay, rng, 1)
        ob.add(lay, np.array([0]), rec)
        sent.append(name)
    data = ob.take(0)
    parser = mavlink.MAVLink(None)
    msgs = parser.parse_buffer(data)
    assert [m.get_type() for m in msgs] == sent
    assert [m.get_seq() for m in msgs] == [0, 1, 2, 3]
    assert all(m.get_srcSystem() == 7 for m in msgs)


def test_signed_packets_equal_pymavlink_and_verify():
    key = bytes(range(32))
    lay = layout("ATTITUDE")
    rng = np.random.default_rng(3)
    rec = _random_record(lay, rng, 1)
    ts = 123456789012
    ob = Outbox(np.array([5], dtype=np.uint8), signing_key=key, time_fn=lambda: 0.0)
    ob._sign_ts[0] = ts - 1  # next timestamp = ts
    ob.add(lay, np.array([0]), rec)
    ours = ob.take(0)
    ref = _pymavlink_pack(lay, rec[0], 5, 0, key=key, ts=ts)
    assert ours == ref
    rx = mavlink.MAVLink(None)
    rx.signing.secret_key = key
    (msg,) = rx.parse_buffer(ours)
    assert msg.get_type() == "ATTITUDE" and rx.signing.goodsig_count == 1
    # a flipped signature byte is refused
    bad = bytearray(ours)
    bad[-1] ^= 0xFF
    rx2 = mavlink.MAVLink(None)
    rx2.signing.secret_key = key
    rx2.robust_parsing = True
    out = rx2.parse_buffer(bytes(bad)) or []
    assert all(m.get_type() == "BAD_DATA" for m in out)


def test_crc_and_signature_helpers_match_references():
    data = b"123456789"
    assert x25crc(data) == 0x6F91  # CRC-16/MCRF4XX check value
    key = b"k" * 32
    pkt = b"\xfd\x01\x01\x00\x00\x01\x01\x00\x00\x00\x00\x12\x34"
    sig = sign_packet(key, pkt, 2, 0x010203040506)
    assert sig[0] == 2 and sig[1:7] == struct.pack("<Q", 0x010203040506)[:6] and len(sig) == 13
