"""PX4's full parameter set in the mock, checked against real PX4 SITL downloads.

``tests/data/px4_params`` holds what real PX4 SITL (airframes 10040 quad and 10045 rover) sent
to ``benchmarks/px4/dump_params.py``: the listed parameters in index order with their raw value
bytes, and the ones PX4 answers by name only. Over real UDP against a mock with one quad and
one rover, a pymavlink ground station downloads the list as MAVProxy does (PARAM_REQUEST_LIST,
then PARAM_REQUEST_READ by index for what is missing) and must get PX4's count, names, types,
indices and bytes; PARAM_REQUEST_READ by name and index, PARAM_SET of a modelled parameter
(COM_OF_LOSS_T changes when Offboard is lost) and of a stored one (echoed on both links, read
back, in the hash), PX4's silences (unknown name, type mismatch, target system 0), the paced
stream (PX4's 20 per pass), and MAVSDK's param plugin.
"""

from __future__ import annotations

import asyncio
import json
import lzma
import struct
import threading
import time
import zlib

import numpy as np
import pytest

from sitl_mock import ConfigError, MockConfig, MockFleet
from sitl_mock.autopilot.params import ParamStore, load_table
from sitl_mock.endpoint.packer import Outbox
from sitl_mock.endpoint.params import BURST, ParamStreams
from sitl_mock.testing import GroundStation

from conftest import REPO

PX4_HOME = (47.397742, 8.545594, 489.4)  # SIH's default home, so SIH_LOC_* match PX4's bytes


def capture(kind: str) -> dict:
    with lzma.open(REPO / "tests" / "data" / "px4_params" / f"px4_sitl_capture_{kind}.json.xz", "rt") as fh:
        return json.load(fh)


def raw_value(m) -> bytes:
    """PARAM_VALUE.param_value's 4 bytes as they travelled."""
    raw = bytes(m.get_msgbuf())
    return (raw[10:10 + min(4, raw[1])] + bytes(4))[:4]


def px4_hash(names_bytes: list[tuple[str, bytes]]) -> int:
    """PX4's param_hash_check, written independently of the mock: crc32part over name + value
    bytes of every listed non-volatile parameter (crc32part = CRC-32 without inversions)."""
    crc = 0
    for name, b in names_bytes:
        for chunk in (name.encode(), b):
            crc = zlib.crc32(chunk, crc ^ 0xFFFFFFFF) ^ 0xFFFFFFFF
    return crc & 0xFFFFFFFF


def download(gs: GroundStation, sysid: int, timeout: float = 20.0):
    """A MAVProxy-style download: list, then re-request missing indices. Returns
    ({index: msg}, hash msg or None, count)."""
    gs.drain()
    gs.mav.param_request_list_send(sysid, 1)
    got, hash_msg, count = {}, None, None
    end = time.monotonic() + timeout
    last = time.monotonic()
    while time.monotonic() < end:
        m = gs.recv("PARAM_VALUE", timeout=0.3)
        if m is not None:
            last = time.monotonic()
            if m.param_id == "_HASH_CHECK":
                hash_msg = m
                continue
            count = m.param_count
            got[m.param_index] = m
            if len(got) == count:
                break
        elif count is not None and time.monotonic() - last > 1.0:
            for k in [k for k in range(count) if k not in got][:100]:
                gs.mav.param_request_read_send(sysid, 1, b"", k)
            last = time.monotonic()
    return got, hash_msg, count


@pytest.fixture(scope="module")
def fleet():
    cfg = MockConfig(n_quads=1, n_rovers=1, home=PX4_HOME).with_free_ports()
    with MockFleet(cfg) as f:
        yield f


@pytest.mark.parametrize("vehicle, kind", [(0, "quad"), (1, "rover")])
def test_download_is_px4_sitls_list(fleet, vehicle, kind):
    cap = capture(kind)
    sysid = vehicle + 1
    with GroundStation(fleet.api_port(vehicle), target=sysid) as gs:
        assert gs.wait_heartbeat() is not None
        got, hash_msg, count = download(gs, sysid)
    assert count == cap["param_count"] == {"quad": 908, "rover": 683}[kind]
    assert sorted(got) == list(range(count))
    px4 = {p["index"]: p for p in cap["params"]}
    assert [got[k].param_id for k in range(count)] == [px4[k]["name"] for k in range(count)]
    assert [got[k].param_type for k in range(count)] == [px4[k]["type"] for k in range(count)]
    assert {got[k].param_count for k in range(count)} == {count}
    # the bytes: PX4's boot values, except the vehicle's own system id
    differ = [px4[k]["name"] for k in range(count) if raw_value(got[k]).hex() != px4[k]["wire_hex"]]
    assert differ == ["MAV_SYS_ID"]
    sid = next(k for k in range(count) if px4[k]["name"] == "MAV_SYS_ID")
    assert struct.unpack("<i", raw_value(got[sid]))[0] == sysid
    # the shipped table says the same, and the hash is PX4's algorithm over what we received
    table = load_table(kind)
    assert [n for n, lst in zip(table.names, table.listed) if lst] == [px4[k]["name"] for k in range(count)]
    assert hash_msg is not None and hash_msg.param_type == 5 and hash_msg.param_index == 65535
    assert hash_msg.param_count == count
    vol = {n for n, v in zip(table.names, table.volatile) if v}
    expect = px4_hash([(got[k].param_id, raw_value(got[k])) for k in range(count) if got[k].param_id not in vol])
    assert struct.unpack("<I", raw_value(hash_msg))[0] == expect


def test_hash_equals_px4s_for_the_same_values():
    """PX4 reported _HASH_CHECK 1800977382 (quad) and 176388018 (rover) with MAV_SYS_ID 8, and a
    second quad boot as instance 6 (MAV_SYS_ID 7) reported 3964786013; volatile values (which
    differed between the boots) are not hashed."""
    s = ParamStore(np.array([0, 0, 1]), np.array([8, 7, 8]))
    assert (s.hash(0), s.hash(1), s.hash(2)) == (1800977382, 3964786013, 176388018)
    s.set(0, "MPC_XY_P", 0.9)
    assert s.hash(0) != 1800977382 and s.hash(1) == 3964786013  # per vehicle
    s.set(0, "MPC_XY_P", load_table("quad").value("MPC_XY_P"))
    assert s.hash(0) == 1800977382 and not s.over


def test_read_by_name_and_index_as_px4(fleet):
    cap = capture("quad")
    px4 = {p["name"]: p for p in cap["params"]}
    with GroundStation(fleet.api_port(0), target=1) as gs:
        assert gs.wait_heartbeat() is not None
        gs.drain()
        gs.mav.param_request_read_send(1, 1, b"COM_OF_LOSS_T", -1)
        m = gs.recv("PARAM_VALUE", cond=lambda m: m.param_id == "COM_OF_LOSS_T")
        assert m is not None and m.param_index == px4["COM_OF_LOSS_T"]["index"] and m.param_value == 1.0
        assert m.param_type == 9 and m.param_count == 908
        gs.mav.param_request_read_send(1, 1, b"", 3)
        m = gs.recv("PARAM_VALUE", cond=lambda m: m.param_index == 3)
        assert m is not None and m.param_id == "BAT1_N_CELLS" and struct.unpack("<i", raw_value(m))[0] == 4
        # an index wins over the name (PX4 reads the name only when the index is -1)
        gs.mav.param_request_read_send(1, 1, b"COM_OF_LOSS_T", 0)
        m = gs.recv("PARAM_VALUE")
        assert m is not None and m.param_id == "ASPD_SCALE_1" and m.param_index == 0
        # a compiled-in parameter PX4 does not list: answered by name, index 65535
        unl = cap["unlisted"][0]
        gs.mav.param_request_read_send(1, 1, unl["name"].encode(), -1)
        m = gs.recv("PARAM_VALUE", cond=lambda m: m.param_id == unl["name"])
        assert m is not None and m.param_index == 65535 and raw_value(m).hex() == unl["wire_hex"]
        # _HASH_CHECK by name
        gs.mav.param_request_read_send(1, 1, b"_HASH_CHECK", -1)
        m = gs.recv("PARAM_VALUE", cond=lambda m: m.param_id == "_HASH_CHECK")
        assert m is not None and m.param_type == 5 and m.param_index == 65535
        assert struct.unpack("<I", raw_value(m))[0] == fleet.param_store.hash(0)
        # PX4's silences: unknown name, index out of range, target system 0 or another system
        gs.drain()
        gs.mav.param_request_read_send(1, 1, b"NOT_A_PARAM", -1)
        gs.mav.param_request_read_send(1, 1, b"", 908)
        gs.mav.param_request_read_send(0, 1, b"COM_OF_LOSS_T", -1)
        gs.mav.param_request_read_send(9, 1, b"COM_OF_LOSS_T", -1)
        gs.mav.param_request_list_send(0, 1)
        assert gs.recv("PARAM_VALUE", timeout=1.0) is None


def test_set_stored_param_echoes_on_both_links_and_reads_back(fleet):
    cfg = fleet.cfg
    with GroundStation(fleet.api_port(0), target=1) as api, GroundStation(cfg.gcs_port, target=1) as gcs:
        assert api.wait_heartbeat() is not None and gcs.wait_heartbeat() is not None
        h0 = fleet.param_store.hash(0)
        api.drain()
        gcs.drain()
        api.mav.param_set_send(1, 1, b"MPC_XY_P", 0.9, 9)
        m = api.recv("PARAM_VALUE", cond=lambda m: m.param_id == "MPC_XY_P")
        assert m is not None and raw_value(m) == struct.pack("<f", 0.9) and m.param_index == 619
        again = api.recv("PARAM_VALUE", timeout=1.0, cond=lambda m: m.param_id == "MPC_XY_P")
        assert again is not None  # PX4 sends it again ~5 ms later on every link
        g = gcs.recv("PARAM_VALUE", cond=lambda m: m.param_id == "MPC_XY_P")
        assert g is not None and raw_value(g) == struct.pack("<f", 0.9)
        api.mav.param_request_read_send(1, 1, b"MPC_XY_P", -1)
        m = api.recv("PARAM_VALUE", cond=lambda m: m.param_id == "MPC_XY_P")
        assert m is not None and raw_value(m) == struct.pack("<f", 0.9)
        assert fleet.param_store.hash(0) != h0
        assert fleet.param_store.get(1, "MPC_XY_P") != pytest.approx(0.9)  # the rover is untouched
        # out of PX4's range is stored as sent (PX4 does not check ranges on PARAM_SET)
        api.mav.param_set_send(1, 1, b"MPC_XY_P", 99.0, 9)
        m = api.recv("PARAM_VALUE", cond=lambda m: m.param_id == "MPC_XY_P" and m.param_value == 99.0)
        assert m is not None
        # an INT32 travels bytewise: bytes that are a signalling NaN as a float survive
        frame = _param_set_frame(1, 1, "CAL_ACC0_ID", struct.pack("<i", 2139095041), 6)
        api.conn.port.sendto(frame, ("127.0.0.1", cfg.local_base_port))
        for _ in range(2):  # the answer and the echo
            m = api.recv("PARAM_VALUE", cond=lambda m: m.param_id == "CAL_ACC0_ID")
            assert m is not None and struct.unpack("<i", raw_value(m))[0] == 2139095041
        # PX4's silences: unknown name, wrong type, target system 0
        api.drain()
        api.mav.param_set_send(1, 1, b"NOT_A_PARAM", 1.0, 9)
        api.mav.param_set_send(1, 1, b"MPC_XY_P", 0.5, 6)  # REAL32 sent as INT32
        api.mav.param_set_send(1, 1, b"CAL_ACC0_ID", 5.0, 9)  # INT32 sent as REAL32
        api.mav.param_set_send(0, 1, b"MPC_XY_P", 0.5, 9)
        assert api.recv("PARAM_VALUE", timeout=1.0) is None
        assert fleet.param_store.get(0, "MPC_XY_P") == 99.0
        for name in ("MPC_XY_P", "CAL_ACC0_ID"):  # put them back for the other tests
            r = fleet.param_store.row(0, name)
            fleet.param_store.set_bits(0, r, int(load_table("quad").bits[r]))
        assert fleet.param_store.hash(0) == h0


def _param_set_frame(sysid: int, compid: int, name: str, value4: bytes, ptype: int) -> bytes:
    """A MAVLink 2 PARAM_SET with exactly these value bytes (pymavlink would go through a float)."""
    from pymavlink.dialects.v20 import common as mavlink
    from pymavlink.generator.mavcrc import x25crc
    payload = value4 + bytes([sysid, compid]) + name.encode().ljust(16, b"\0") + bytes([ptype])
    while len(payload) > 1 and payload[-1] == 0:
        payload = payload[:-1]
    cls = mavlink.MAVLink_param_set_message
    hdr = bytes([0xFD, len(payload), 0, 0, 0, 245, 190]) + cls.id.to_bytes(3, "little")
    crc = x25crc(hdr[1:] + payload)
    crc.accumulate(bytes([cls.crc_extra]))
    return hdr + payload + crc.crc.to_bytes(2, "little")


def test_set_live_param_changes_offboard_loss_time(fleet):
    """COM_OF_LOSS_T set to 3 s over PARAM_SET: the rover leaves Offboard ~3 s after its last
    setpoint (the default 1 s would have it leave after ~1 s). Out-of-range values are clamped
    to the mock's range and the answer says so; NaN is not taken."""
    with GroundStation(fleet.api_port(1), target=2) as gs:
        assert gs.wait_heartbeat() is not None
        gs.mav.param_set_send(2, 1, b"COM_OF_LOSS_T", 1000.0, 9)
        m = gs.recv("PARAM_VALUE", cond=lambda m: m.param_id == "COM_OF_LOSS_T")
        assert m is not None and m.param_value == 60.0  # clamped to 0..60
        gs.mav.param_set_send(2, 1, b"COM_OF_LOSS_T", float("nan"), 9)
        m = gs.recv("PARAM_VALUE", cond=lambda m: m.param_id == "COM_OF_LOSS_T")
        assert m is not None and m.param_value == 60.0
        gs.mav.param_set_send(2, 1, b"COM_OF_LOSS_T", 3.0, 9)
        m = gs.recv("PARAM_VALUE", cond=lambda m: m.param_id == "COM_OF_LOSS_T" and m.param_value == 3.0)
        assert m is not None and fleet.ap.of_loss_t[1] == 3.0
        assert gs.command(400, 1).result == 0
        stop = threading.Event()

        def stream():
            while not stop.is_set():
                gs.velocity_ned(0.3, 0.0, 0.0, 0.0)
                time.sleep(0.05)

        th = threading.Thread(target=stream, daemon=True)
        th.start()
        try:
            time.sleep(0.4)
            assert gs.set_mode(6).result == 0
            _wait(lambda: fleet.truth(1)["mode"] == "OFFBOARD", 5, "offboard")
            time.sleep(0.5)
        finally:
            stop.set()
            th.join(2)
        t_stop = fleet.sim_time
        _wait(lambda: fleet.truth(1)["mode"] != "OFFBOARD", 10, "offboard loss")
        dt = fleet.sim_time - t_stop
        assert 2.5 <= dt <= 4.2, dt  # 3 s, plus scheduling slack (the default would be ~1 s)
        assert gs.command(400, 0).result == 0
        gs.mav.param_set_send(2, 1, b"COM_OF_LOSS_T", 1.0, 9)
        assert gs.recv("PARAM_VALUE", cond=lambda m: m.param_id == "COM_OF_LOSS_T" and m.param_value == 1.0)


def _wait(pred, timeout, what):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return
        time.sleep(0.02)
    raise AssertionError(f"timed out: {what}")


def test_list_is_paced_like_px4_on_the_sim_clock(fleet):
    """PX4 streams 20 PARAM_VALUE per ~20 ms pass (908 + the hash in 0.88-0.90 s measured);
    the mock the same on its simulated clock, never in one burst."""
    px4 = capture("quad")["arrivals_s"]
    assert 0.8 < px4[-1] - px4[0] < 1.0
    with GroundStation(fleet.api_port(0), target=1) as gs:
        assert gs.wait_heartbeat() is not None
        gs.drain()
        t0 = fleet.sim_time
        gs.mav.param_request_list_send(1, 1)
        first = gs.recv("PARAM_VALUE")
        t_first = fleet.sim_time
        last = gs.recv("PARAM_VALUE", timeout=10, cond=lambda m: m.param_index == m.param_count - 1)
        t_last = fleet.sim_time
    assert first is not None and first.param_id == "_HASH_CHECK" and last is not None
    assert t_first - t0 < 0.5
    assert t_last - t0 >= 0.85  # 46 passes of 20 ms at least: not a burst
    assert t_last - t0 < 3.0  # and not stalled (upper bound loose: the test thread may lag)


def test_stream_passes_hash_restart_and_stop():
    """ParamStreams on its own, tick by tick (sim time): 20 per 20 ms pass with the hash first,
    46 passes for 908; a second request restarts at index 0 without the hash; PARAM_SET
    _HASH_CHECK stops it."""
    from pymavlink.dialects.v20 import common as mavlink
    store = ParamStore(np.array([0, 1]), np.array([1, 2]))
    sent: list[bytes] = []
    ob = Outbox(np.array([1, 2], dtype=np.uint8))

    def flush(rows):
        for r in rows:
            sent.append(ob.take(int(r)))

    ob.on_full = flush
    ps = ParamStreams(2, store, ob)
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    muted = np.zeros(2, dtype=bool)

    def run(t):
        ps.tick(t, muted)
        flush([0, 1])
        out = []
        for d in sent:
            out += [m for m in (parser.parse_buffer(d) or []) if m.get_type() == "PARAM_VALUE"]
        sent.clear()
        return out

    ps.request_list(0)
    ps.request_list(1)
    per_pass, msgs, t = [], [], 0.0
    while ps.active and t < 5:
        got = run(t)
        per_pass.append(len(got))
        msgs += got
        t = round(t + 0.01, 6)  # the fleet's 100 Hz telemetry tick
    q = [m for m in msgs if m.get_srcSystem() == 1]
    r = [m for m in msgs if m.get_srcSystem() == 2]
    assert [m.param_index for m in q] == [65535] + list(range(908))
    assert [m.param_index for m in r] == [65535] + list(range(683))
    assert max(per_pass) == 2 * BURST and per_pass[1] == 0  # one pass per 20 ms, 20 each
    assert sum(1 for k in per_pass if k) == 46  # ceil(909 / 20)
    # restart while streaming: back to 0, no second hash
    ps.request_list(0)
    run(t)
    ps.request_list(0)
    got = run(t + 0.02)
    assert got[0].param_index == 0 and all(m.param_id != "_HASH_CHECK" for m in got)
    ps.stop(0)
    assert run(t + 0.04) == [] and ps.active == 0


def test_config_params_any_px4_name_and_clear_errors():
    f = MockFleet(MockConfig(n_quads=1, n_rovers=1, params={"MPC_XY_P": 0.8, "MPC_XY_VEL_MAX": 5,
                                                           "COM_OBL_RC_ACT": 4}))
    s = f.param_store
    assert s.get(0, "MPC_XY_P") == pytest.approx(0.8) and s.get(1, "MPC_XY_P") == pytest.approx(0.8)
    assert f.ap.obl_act.tolist() == [4, 4] and f.quads.params.xy_vel_max[0] == 5.0
    # `param set` at boot lists parameters PX4's rover does not use: PX4 SITL 10045 booted with
    # PX4_PARAM_MPC_XY_P=0.8 PX4_PARAM_MPC_XY_VEL_MAX=5 listed 685, them at indices 391, 392
    assert s.count(0) == 908 and s.count(1) == 685
    assert s.index(1, s.row(1, "MPC_XY_P")) == 391 and s.index(1, s.row(1, "MPC_XY_VEL_MAX")) == 392
    assert len(s.over) == 0  # configuration is shared, not per vehicle
    for params, needle in (({"NOPE": 1}, r"params\.NOPE: unknown PX4 parameter"),
                           ({"COM_OF_LOSS": 1}, r"did you mean COM_OF_LOSS_T"),
                           ({"COM_OBL_RC_ACT": 1.5}, r"params\.COM_OBL_RC_ACT: INT32 parameter"),
                           ({"COM_OF_LOSS_T": 99}, r"params\.COM_OF_LOSS_T: 99 outside the mock's range 0\.\.60"),
                           ({"MPC_XY_P": 5}, r"params\.MPC_XY_P: 5 outside PX4's range 0\.\.2"),
                           ({"MAV_SYS_ID": 3}, r"params\.MAV_SYS_ID: set by the mock"),
                           ({"SIH_LOC_LAT0": 3}, r"params\.SIH_LOC_LAT0: set by the mock from the home"),
                           ({"MPC_XY_P": "fast"}, r"params\.MPC_XY_P: expected a number")):
        with pytest.raises(ConfigError, match=needle):
            MockFleet(MockConfig(params=params))


def test_cli_param_accepts_any_px4_name(capsys):
    from sitl_mock.__main__ import build_parser, config_from_args, main
    cfg, _ = config_from_args(build_parser().parse_args(["--param", "EKF2_ACC_NOISE=1.0", "--param",
                                                         "COM_OBL_RC_ACT=4"]))
    assert cfg.params == {"EKF2_ACC_NOISE": 1.0, "COM_OBL_RC_ACT": 4.0}
    for bad in ("EKF2_ACC_NOIZE=1", "COM_OBL_RC_ACT=1.5"):
        assert main(["--param", bad]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("sitl_mock: error: params.")


def test_memory_is_shared_not_per_vehicle():
    """The tables are per airframe; a vehicle costs its overrides only (none until a PARAM_SET)."""
    small = ParamStore(np.array([0, 1]), np.array([1, 2]))
    big = ParamStore(np.r_[np.zeros(200, int), np.ones(40, int)], 1 + np.arange(240))
    assert big.nbytes()["shared"] == small.nbytes()["shared"] < 200_000
    assert big.nbytes()["overrides"] == 0
    assert big.get(239, "MAV_SYS_ID") == 240 and big.get(10, "MAV_SYS_ID") == 11
    rows, bits = big.batch(0, np.array([5, 6]), np.array([513, 513]))  # index 513: MAV_SYS_ID
    assert big.views[0].table.names[rows[0]] == "MAV_SYS_ID" and bits.tolist() == [6, 7]
    assert load_table("quad") is load_table("quad")  # loaded once per process


def test_mavsdk_get_all_params_returns_px4s_set(fleet):
    from mavsdk import ComponentType, Configuration
    from mavsdk.asyncio import Mavsdk
    from mavsdk.asyncio.plugins.param import ParamAsync

    async def run():
        cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        async with Mavsdk(cfg) as m:
            await m.add_any_connection(f"udpin://127.0.0.1:{fleet.api_port(0)}")
            system = await m.first_autopilot(timeout_s=15)
            assert system is not None
            p = ParamAsync(system)
            allp = await asyncio.wait_for(p.get_all_params(), 60)
            sysid = await p.get_param_int("MAV_SYS_ID")
            return allp, sysid

    allp, sysid = asyncio.run(run())
    cap = capture("quad")
    ints = {x.name for x in allp.int_params}
    floats = {x.name for x in allp.float_params}
    assert ints | floats == {p["name"] for p in cap["params"]}
    assert ints == {p["name"] for p in cap["params"] if p["type"] == 6} and len(ints) == 285
    assert len(floats) == 623 and not allp.custom_params
    assert sysid == 1
    vals = {x.name: x.value for x in allp.float_params}
    assert vals["MPC_XY_VEL_MAX"] == 12.0 and vals["MPC_ACC_HOR_MAX"] == 5.0
