"""MAVLink 2 signing: with a key the vehicles sign what they send and ignore unsigned or
wrongly signed commands and setpoints (counted, reported once in STATUSTEXT)."""

import os
import time

import pytest

from sitl_mock import MockConfig, MockFleet, load_signing_key
from sitl_mock.testing import GroundStation


@pytest.fixture(scope="module")
def signed_fleet():
    key = os.urandom(32)
    cfg = MockConfig(estimator="ideal", n_quads=1, signing_key=key, speed=1.0).with_free_ports()
    with MockFleet(cfg) as f:
        yield f, key


def test_right_key_is_obeyed_and_replies_are_signed(signed_fleet):
    f, key = signed_fleet
    with GroundStation(f.api_port(0), signing_key=key) as gs:
        hb = gs.wait_heartbeat()
        assert hb is not None and hb._signed  # verified by pymavlink with our key
        ack = gs.command(512, 148)
        assert ack is not None and ack.result == 0 and ack._signed
        assert gs.conn.mav.signing.goodsig_count > 0 and gs.conn.mav.signing.badsig_count == 0


def test_unsigned_and_wrong_key_commands_are_ignored(signed_fleet):
    f, _ = signed_fleet
    before = f.truth(0)["rx_bad_signature"]
    with GroundStation(f.api_port(0)) as gs:  # no key
        assert gs.wait_heartbeat() is not None
        gs.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
        gs.velocity_ned(1, 0, 0, 0)
        seen = []
        end = time.monotonic() + 2.0
        while time.monotonic() < end:
            m = gs.recv(["COMMAND_ACK", "STATUSTEXT"], timeout=0.3)
            if m is not None:
                seen.append(m)
        assert not [m for m in seen if m.get_type() == "COMMAND_ACK"]  # ignored: no ACK
        notes = [m.text for m in seen if m.get_type() == "STATUSTEXT" and "signed" in m.text]
        assert len(notes) == 1  # reported once
    with GroundStation(f.api_port(0), signing_key=os.urandom(32)) as bad:
        bad.conn.mav.signing.allow_unsigned_callback = lambda mav, msgid: True  # read the vehicle anyway
        assert bad.command(400, 1, timeout=1.5) is None
    tr = f.truth(0)
    assert not tr["armed"] and tr["setpoints_received"] == 0
    assert tr["rx_bad_signature"] >= before + 3


def test_key_file_formats(tmp_path):
    key = bytes(range(32))
    hexfile = tmp_path / "k.hex"
    hexfile.write_text(key.hex()[:32] + "\n  " + key.hex()[32:] + "\n")
    rawfile = tmp_path / "k.bin"
    rawfile.write_bytes(key)
    assert load_signing_key(str(hexfile)) == key and load_signing_key(str(rawfile)) == key
    bad = tmp_path / "bad"
    bad.write_text("xyz")
    from sitl_mock import ConfigError
    with pytest.raises(ConfigError, match="64 hexadecimal"):
        load_signing_key(str(bad))
