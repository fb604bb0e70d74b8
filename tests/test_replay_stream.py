"""``--stream URL --speed K``: the tlog is re-sent over real UDP on 127.0.0.1 with its timing
divided by K; recorded back, it is the same flight."""

from __future__ import annotations

import socket
import threading
import time

import numpy as np
import pytest

from fleetctl.errors import UsageError
from fleetctl.logs.replay import replay
from fleetctl.logs.stream import stream_tlog
from fleetctl.logs.synth import write_synthetic_tlog
from fleetctl.logs.tlog import TlogWriter
from fleetctl.logs.tlog_reader import TlogReader


class Recorder(threading.Thread):
    """A ground station: receives on 127.0.0.1:port, logs every datagram to a tlog with its
    arrival time, mapped back to log time by ``speed``."""

    def __init__(self, port: int, path, speed: float, t_log0: float):
        super().__init__(daemon=True)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(0.2)
        self.writer = TlogWriter(path).open()
        self.speed, self.t_log0 = speed, t_log0
        self.arrivals: list[tuple[float, bytes]] = []
        self.stop_flag = threading.Event()
        self.t_first = None

    def run(self):
        while not self.stop_flag.is_set():
            try:
                data, _ = self.sock.recvfrom(65535)
            except socket.timeout:
                continue
            now = time.monotonic()
            if self.t_first is None:
                self.t_first = now
            t_log = self.t_log0 + (now - self.t_first) * self.speed
            self.arrivals.append((now, data))
            self.writer.write(data, t_wall=t_log)
        self.writer.close()
        self.sock.close()


@pytest.mark.parametrize("speed", [8.0])
def test_restream_recorded_back_equals_original(tmp_path, udp_ports, speed):
    src = tmp_path / "flight.tlog"
    truth = write_synthetic_tlog(src, n_vehicles=3, duration=4.0)
    # the original packets and their log times
    orig = []
    for b in TlogReader(src, messages=()).batches():
        orig += [(int(b.ts_us[k]), b.packet(k)) for k in range(len(b))]
    (port,) = udp_ports(1)
    back = tmp_path / "back" / "flight.tlog"
    rec = Recorder(port, back, speed, orig[0][0] * 1e-6)
    rec.start()
    st = stream_tlog(src, f"udpout://127.0.0.1:{port}", speed)
    deadline = time.monotonic() + 10
    while len(rec.arrivals) < len(orig) and time.monotonic() < deadline:
        time.sleep(0.05)
    rec.stop_flag.set()
    rec.join(5)
    assert st.packets == len(orig) == truth.n_messages
    span = (orig[-1][0] - orig[0][0]) * 1e-6
    assert st.log_span_s == pytest.approx(span)
    assert st.wall_s >= 0.95 * span / speed          # never faster than the schedule
    assert st.wall_s <= span / speed + 5.0
    # the same packets, in the same order (loopback UDP, large receive buffer)
    assert [p for _, p in rec.arrivals] == [p for _, p in orig]
    # with their timing: arrival k about (log time k) / speed after the first (up to a common
    # offset; a loaded machine delays some packets but never runs ahead of the schedule)
    arr = np.array([a for a, _ in rec.arrivals]) - rec.arrivals[0][0]
    due = (np.array([t for t, _ in orig]) - orig[0][0]) * 1e-6 / speed
    late = arr - due
    assert np.median(late - late.min()) < 0.05
    assert arr[-1] >= 0.9 * due[-1]
    assert np.corrcoef(arr, due)[0, 1] > 0.99
    # and the replay of what was recorded back is the replay of the original
    a = replay(src, radius=2.5, figures=False).summary
    b = replay(back, radius=2.5, figures=False).summary
    for va, vb in zip(a["vehicles"], b["vehicles"]):
        assert va["sysid"] == vb["sysid"] and va["samples"] == vb["samples"]
        assert va["path_length_m"] == pytest.approx(vb["path_length_m"], rel=1e-9)
        assert va["max_speed_m_s"] == vb["max_speed_m_s"]
        assert va["modes"] == vb["modes"]
        assert vb["duration_s"] == pytest.approx(va["duration_s"], abs=0.05 * speed + 0.2)
    assert b["min_pair_distance"] == pytest.approx(a["min_pair_distance"], abs=0.05)
    assert b["connected_throughout"] == a["connected_throughout"]
    assert a["origins"] == b["origins"]


def test_stream_rejects_bad_speed_and_link(tmp_path):
    src = tmp_path / "f.tlog"
    write_synthetic_tlog(src, n_vehicles=1, duration=1.0)
    with pytest.raises(UsageError, match="--speed"):
        stream_tlog(src, "udpout://127.0.0.1:9", 0.0)
    from fleetctl.errors import LinkError

    with pytest.raises(LinkError, match="unknown link form"):
        stream_tlog(src, "carrier-pigeon://x", 1.0)


def test_cli_stream(tmp_path, udp_ports):
    from typer.testing import CliRunner

    from fleetctl.cli import app

    src = tmp_path / "run"
    src.mkdir()
    truth = write_synthetic_tlog(src / "flight.tlog", n_vehicles=2, duration=2.0)
    (port,) = udp_ports(1)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    sock.bind(("127.0.0.1", port))
    sock.settimeout(2.0)
    try:
        r = CliRunner().invoke(app, ["replay", str(src), "--stream", f"udpout://127.0.0.1:{port}", "--speed", "20"])
        assert r.exit_code == 0, r.output
        assert f"sent {truth.n_messages} packets" in r.stdout
        got = 0
        try:
            while True:
                sock.recvfrom(65535)
                got += 1
        except socket.timeout:
            pass
        assert got == truth.n_messages
    finally:
        sock.close()
    r = CliRunner().invoke(app, ["replay", str(src / "flight.tlog"), "--stream", "udpout://127.0.0.1:1", "--speed", "-2"])
    assert r.exit_code == 2 and "--speed" in r.stderr
