"""Download the full parameter list of a running PX4 SITL instance and write it as JSON.

Pymavlink only. Listens where PX4's offboard link sends (``udpin:127.0.0.1:14540+i``), or speaks
first to any of PX4's local ports (``--to 127.0.0.1:18570+i`` for the GCS link), asks for
AUTOPILOT_VERSION, sends PARAM_REQUEST_LIST, re-requests missing indices by PARAM_REQUEST_READ
(as MAVProxy and QGroundControl do) and writes every parameter in PX4's index order with its
MAVLink type, value (INT32 decoded from PX4's bytewise encoding) and raw bytes, the
``_HASH_CHECK`` value PX4 sends first, and the arrival times of the stream (to compare the
pacing). With ``--metadata`` it also reads, by name, every parameter of PX4's parameters.json
that PX4 does not list.

    python benchmarks/px4/dump_params.py --listen 14547 --sysid 8 \
        --metadata ../shared/px4-sitl/etc/extras/parameters.json.xz --out quad.json
    python benchmarks/px4/build_param_data.py quad.json ../shared/px4-sitl/etc/extras/parameters.json.xz \
        sitl_mock/data/px4_params_quad.json.xz --airframe-name sihsim_quadx

This regenerates the data shipped in ``sitl_mock/data`` from a real PX4 SITL
(``../shared/px4-sitl/start``); see ``sitl_mock/data/README.md``.
"""

from __future__ import annotations

import argparse
import json
import lzma
import os
import struct
import sys
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

_INT_TYPES = {1: "<B", 2: "<b", 3: "<H", 4: "<h", 5: "<I", 6: "<i"}


def wire_bytes(m) -> bytes:
    """The 4 bytes of PARAM_VALUE.param_value exactly as received (no float round trip, which
    would quiet signalling-NaN bit patterns of integer values)."""
    raw = bytes(m.get_msgbuf())
    off = 10 if raw[0] == 0xFD else 6
    return (raw[off:off + 4] + bytes(4))[:4]


def value_of(param_type: int, raw: bytes):
    """Decoded value: integers from their bytes (PX4's bytewise encoding), REAL32 as a float."""
    if param_type in _INT_TYPES:
        fmt = _INT_TYPES[param_type]
        return struct.unpack(fmt, raw[:struct.calcsize(fmt)])[0]
    return struct.unpack("<f", raw)[0]


def dump(conn, sysid: int, compid: int, hello, timeout: float, extra_names=()) -> dict:
    def send_hello():
        if hello is not None:
            conn.mav.heartbeat_send(6, 8, 0, 0, 4)  # a GCS heartbeat: PX4 answers the sender

    send_hello()
    hb = None
    end = time.monotonic() + timeout
    while hb is None and time.monotonic() < end:
        m = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=1.0)
        if m is not None and m.get_srcSystem() == sysid:
            hb = m
        else:
            send_hello()
    if hb is None:
        raise SystemExit(f"dump_params: no HEARTBEAT from system {sysid} within {timeout} s")
    version = None
    for _ in range(5):
        conn.mav.command_long_send(sysid, compid, 512, 0, 148, 0, 0, 0, 0, 0, 0)
        version = conn.recv_match(type="AUTOPILOT_VERSION", blocking=True, timeout=1.0)
        if version is not None:
            break
    # drain what is queued, then ask for the list and time-stamp every PARAM_VALUE
    while conn.recv_match(blocking=False) is not None:
        pass
    got: dict[int, object] = {}
    arrivals = []
    hash_check = None
    count = None
    t0 = time.monotonic()
    conn.mav.param_request_list_send(sysid, compid)
    last = time.monotonic()
    rounds = 0
    while True:
        m = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.5)
        now = time.monotonic()
        if m is not None:
            if m.get_srcSystem() != sysid:
                continue
            last = now
            arrivals.append(round(now - t0, 6))
            if m.param_id == "_HASH_CHECK":
                raw = wire_bytes(m)
                hash_check = {"wire_hex": raw.hex(), "param_type": m.param_type,
                              "param_index": m.param_index, "param_count": m.param_count,
                              "value": value_of(m.param_type, raw)}
                continue
            count = m.param_count
            got[m.param_index] = m
            if len(got) == count:
                break
            continue
        if count is not None and now - last > 1.0:
            missing = [k for k in range(count) if k not in got]
            if not missing or rounds > 20:
                break
            rounds += 1
            for k in missing[:50]:
                conn.mav.param_request_read_send(sysid, compid, b"", k)
            last = now
        elif count is None and now - t0 > timeout:
            raise SystemExit("dump_params: no PARAM_VALUE received")
    params = []
    for k in sorted(got):
        m = got[k]
        raw = wire_bytes(m)
        params.append({"index": k, "name": m.param_id, "type": m.param_type,
                       "value": value_of(m.param_type, raw), "wire_hex": raw.hex()})
    unlisted, absent = [], []
    if extra_names:
        listed = {p["name"] for p in params}
        unlisted, absent = read_by_name(conn, sysid, compid, [n for n in extra_names if n not in listed])
    values = {p["name"]: p["value"] for p in params}
    return {
        "source": "PX4 SITL, PARAM_REQUEST_LIST over MAVLink (benchmarks/px4/dump_params.py)",
        "captured_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "sysid": sysid,
        "heartbeat": {"type": hb.type, "autopilot": hb.autopilot},
        "flight_sw_version": getattr(version, "flight_sw_version", None),
        "flight_custom_version": bytes(getattr(version, "flight_custom_version", b"") or b"").hex()
        if version is not None else None,
        "capabilities": getattr(version, "capabilities", None),
        "airframe": values.get("SYS_AUTOSTART"),
        "param_count": count,
        "complete": count is not None and len(got) == count,
        "re_requested_rounds": rounds,
        "hash_check": hash_check,
        "arrivals_s": arrivals,
        "params": params,
        "unlisted": unlisted,
        "unlisted_absent": absent,
    }


def read_by_name(conn, sysid: int, compid: int, names: list[str], chunk: int = 20):
    """PARAM_REQUEST_READ by name for parameters PX4 does not list (compiled in, but not used by
    a running module: PX4 still answers them, with param_index 65535). Returns (found, absent)."""
    found: dict[str, dict] = {}
    todo = list(names)
    for _attempt in range(4):
        missing = []
        for k in range(0, len(todo), chunk):
            part = todo[k:k + chunk]
            for n in part:
                conn.mav.param_request_read_send(sysid, compid, n.encode(), -1)
            want = set(part)
            end = time.monotonic() + 0.5
            while want and time.monotonic() < end:
                m = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.1)
                if m is None or m.get_srcSystem() != sysid or m.param_id not in want:
                    continue
                raw = wire_bytes(m)
                found[m.param_id] = {"index": m.param_index, "name": m.param_id, "type": m.param_type,
                                     "value": value_of(m.param_type, raw), "wire_hex": raw.hex()}
                want.discard(m.param_id)
            missing += sorted(want)
        todo = missing
        if not todo:
            break
    return [found[n] for n in sorted(found)], sorted(todo)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    g = ap.add_mutually_exclusive_group(required=True)
    g.add_argument("--listen", type=int, help="UDP port on 127.0.0.1 PX4 sends to (offboard link: 14540+i)")
    g.add_argument("--to", type=str, help="HOST:PORT of a PX4 local port to speak to first (GCS link: 18570+i)")
    ap.add_argument("--sysid", type=int, required=True, help="PX4's MAV_SYS_ID (instance i: i+1)")
    ap.add_argument("--compid", type=int, default=1)
    ap.add_argument("--timeout", type=float, default=30.0)
    ap.add_argument("--out", type=str, required=True)
    ap.add_argument("--metadata", type=str, default=None,
                    help="PX4's parameters.json(.xz): also read every parameter it names that PX4 does "
                         "not list, by name (PX4 answers those with param_index 65535)")
    a = ap.parse_args(argv)
    extra = ()
    if a.metadata:
        opener = lzma.open if a.metadata.endswith(".xz") else open
        with opener(a.metadata, "rt") as fh:
            extra = [p["name"] for p in json.load(fh)["parameters"]]
    if a.listen is not None:
        conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{a.listen}", source_system=245,
                                          source_component=190, dialect="common")
        hello = None
    else:
        conn = mavutil.mavlink_connection(f"udpout:{a.to}", source_system=245, source_component=190,
                                          dialect="common")
        hello = a.to
    try:
        data = dump(conn, a.sysid, a.compid, hello, a.timeout, extra)
    finally:
        conn.close()
    with open(a.out, "w") as fh:
        json.dump(data, fh, indent=1)
    arr = data["arrivals_s"]
    span = arr[-1] - arr[0] if arr else float("nan")
    print(f"{a.out}: {len(data['params'])} of {data['param_count']} parameters, airframe "
          f"{data['airframe']}, stream {span:.3f} s, re-request rounds {data['re_requested_rounds']}; "
          f"{len(data['unlisted'])} more by name, {len(data['unlisted_absent'])} named in the metadata "
          f"but not answered")
    return 0 if data["complete"] else 1


if __name__ == "__main__":
    sys.exit(main())
