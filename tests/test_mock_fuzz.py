"""Bad input: random bytes, mutated real MAVLink (bit flips, truncation, splices, CRC errors),
messages for other system ids and a flood are fed to one vehicle for a bounded time (seeded).
The mock keeps running, counts what it dropped, keeps its other vehicle flying, and the fuzzed
vehicle still answers heartbeats and commands afterwards."""

import math
import random
import socket
import time

from pymavlink.dialects.v20 import common as mavlink

from sitl_mock import MockConfig, MockFleet
from sitl_mock.testing import GroundStation

FUZZ_SECONDS = 8.0


def _valid_packets(rng: random.Random, sysid: int) -> list[bytes]:
    """Real pymavlink-encoded packets, some for us, some for other systems, odd values."""
    mav = mavlink.MAVLink(None, srcSystem=rng.choice([245, 255, 1, 0]), srcComponent=190)
    f = lambda: rng.choice([0.0, 1.0, -1.0, 1e9, -1e9, math.nan, math.inf, -math.inf, rng.uniform(-50, 50)])  # noqa: E731
    tgt = rng.choice([sysid, 0, sysid + 1, 200])
    msgs = [
        mavlink.MAVLink_command_long_message(tgt, rng.choice([0, 1, 7]), rng.choice([400, 176, 22, 21, 20, 511, 512, 520, 510, 31000, rng.randrange(65536)]),
                                             0, f(), f(), f(), f(), f(), f(), f()),
        mavlink.MAVLink_command_int_message(tgt, 1, rng.choice([0, 1, 5, 6]), rng.choice([176, 22, 511, rng.randrange(65536)]), 0, 0,
                                            f(), f(), f(), f(), rng.randrange(-2**31, 2**31), rng.randrange(-2**31, 2**31), f()),
        mavlink.MAVLink_set_position_target_local_ned_message(rng.randrange(2**32), tgt, 1, rng.choice([1, 8, 7, 0]), rng.randrange(4096),
                                                              f(), f(), f(), f(), f(), f(), f(), f(), f(), f(), f()),
        mavlink.MAVLink_set_position_target_global_int_message(0, tgt, 1, rng.choice([5, 6, 11]), rng.randrange(4096),
                                                               rng.randrange(-2**31, 2**31), rng.randrange(-2**31, 2**31), f(), f(), f(), f(), f(), f(), f(), f(), f()),
        mavlink.MAVLink_param_set_message(tgt, 1, rng.choice([b"COM_OF_LOSS_T", b"MAV_SYS_ID", b"NOPE", bytes(rng.randrange(256) for _ in range(16))]),
                                          f(), rng.randrange(256)),
        mavlink.MAVLink_param_request_read_message(tgt, 1, b"MPC_XY_VEL_MAX", rng.randrange(-1, 40)),
        mavlink.MAVLink_param_request_list_message(tgt, 1),
        mavlink.MAVLink_set_mode_message(tgt, rng.randrange(256), rng.randrange(2**32)),
        mavlink.MAVLink_timesync_message(rng.randrange(2), rng.randrange(2**63)),
        mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3),
        mavlink.MAVLink_mission_request_list_message(tgt, 1, rng.randrange(256)),
    ]
    out = []
    for m in msgs:
        try:
            out.append(bytes(m.pack(mav)))
        except Exception:  # pymavlink refuses some values (e.g. int overflow): skip them
            pass
    return out


def _mutate(rng: random.Random, pkt: bytes) -> bytes:
    b = bytearray(pkt)
    op = rng.randrange(6)
    if op == 0 and b:  # bit flips (CRC errors)
        for _ in range(rng.randint(1, 4)):
            b[rng.randrange(len(b))] ^= 1 << rng.randrange(8)
    elif op == 1:  # truncation
        b = b[: rng.randrange(len(b) + 1)]
    elif op == 2:  # wrong length byte
        if len(b) > 1:
            b[1] = rng.randrange(256)
    elif op == 3:  # splice random garbage in
        pos = rng.randrange(len(b) + 1)
        b[pos:pos] = bytes(rng.randrange(256) for _ in range(rng.randint(1, 40)))
    elif op == 4:  # many packets in one datagram
        b = b * rng.randint(2, 20)
    # op 5: unchanged (valid)
    return bytes(b)


def test_fuzzed_vehicle_survives_and_others_keep_flying():
    rng = random.Random(1234)
    cfg = MockConfig(estimator="ideal", n_quads=2, speed=1.0).with_free_ports()
    with MockFleet(cfg) as fleet, GroundStation(fleet.api_port(1), target=2) as other:
        assert other.command(400, 1).result == 0
        assert other.command(22).result == 0
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        target = ("127.0.0.1", cfg.local_base_port)  # vehicle 0's API socket
        target_gcs = ("127.0.0.1", cfg.gcs_local_base_port)
        sent = 0
        end = time.monotonic() + FUZZ_SECONDS
        while time.monotonic() < end:
            kind = rng.random()
            if kind < 0.25:
                data = bytes(rng.randrange(256) for _ in range(rng.randint(0, 300)))
            elif kind < 0.3:
                data = b"\xfd" * rng.randint(1, 600)  # many start markers
            else:
                pkts = _valid_packets(rng, 1)
                data = b"".join(_mutate(rng, p) for p in rng.sample(pkts, rng.randint(1, 3)))
            try:
                tx.sendto(data[:65000], target if rng.random() < 0.8 else target_gcs)
                sent += 1
            except OSError:
                pass
            if sent % 200 == 0:
                time.sleep(0.01)  # a flood, but leave the machine breathing
        tx.close()
        assert fleet.running and fleet.error is None
        c = fleet.counters()
        assert c["api.rx_datagrams"] > 100 and c["api.rx_bad"] > 10
        # the fuzzed vehicle still answers heartbeats and commands
        with GroundStation(fleet.api_port(0), target=1) as gs:
            # the fuzzer spoke last, so (as PX4) the vehicle answers the fuzzer: say hello, and
            # keep saying it at 1 Hz as a real ground station's heartbeat does (the first hello
            # can be dropped while the vehicle's receive buffer is still full of the flood)
            hb = None
            deadline = time.monotonic() + 15.0
            while hb is None and time.monotonic() < deadline:
                gs.hello(cfg.local_base_port)
                hb = gs.wait_heartbeat(timeout=1.0)
            assert hb is not None
            # flood datagrams still queued can make the vehicle answer the fuzzer again: keep
            # saying hello (a real ground station heartbeats at 1 Hz) while retrying the command
            ack = None
            deadline = time.monotonic() + 15.0
            while ack is None and time.monotonic() < deadline:
                gs.hello(cfg.local_base_port)
                ack = gs.command(512, 148)
            assert ack is not None and ack.result == 0
            assert gs.recv("AUTOPILOT_VERSION") is not None
        # the other vehicle flew on meanwhile
        # (the flood can slow the single mock thread below real time: give its sim clock time to
        # finish the take-off, then it must be airborne at MIS_TAKEOFF_ALT, not landed or fallen)
        deadline = time.monotonic() + 20.0
        while True:
            tr = fleet.truth(1)
            if (-3.0 < tr["local_position_ned"][2] < -2.0) or time.monotonic() > deadline:
                break
            time.sleep(0.2)
        assert tr["armed"] and not tr["landed"] and -3.0 < tr["local_position_ned"][2] < -2.0, tr
        assert other.recv("HEARTBEAT", timeout=3) is not None
